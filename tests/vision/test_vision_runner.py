"""Tracking in a child process: results through the queue, rest per cycle, failures reported."""

from __future__ import annotations

import math
import os
import signal
import time

import pytest

from smatui.vision.cameras import SceneConfig, SineLift
from smatui.vision.runner import SyntheticSpec, TrackerRunner, TrackingError, VideoSpec


def test_commanded_frames_in_child_process(vh):
    with TrackerRunner(SyntheticSpec(SceneConfig(seed=2), live=False), tag_size_mm=25.0, keep_truth=True) as r:
        assert r.intrinsics is not None and not r.intrinsics.is_default
        commands = [(i * 0.2, 0.1 * i, 1.5 * i) for i in range(12)]
        commands[5] = (1.0, None, None)  # hidden tag
        for t, dx, dy in commands:
            r.submit(t, dx, dy)
        pts = r.wait_for(12, timeout_s=15)
        child_pid = r.pid
        # the tracker yields the CPU to the control loop
        assert os.getpriority(os.PRIO_PROCESS, child_pid) > os.getpriority(os.PRIO_PROCESS, 0)
        assert os.sched_getscheduler(child_pid) == os.SCHED_OTHER
    assert [p.index for p in pts] == list(range(12))
    assert [p.t_s for p in pts] == pytest.approx([c[0] for c in commands])
    assert not pts[5].detected and math.isnan(pts[5].dy_mm)
    errs = [(p.dx_mm - dx, p.dy_mm - dy) for p, (_, dx, dy) in zip(pts, commands) if dx is not None]
    assert vh.rms(errs) < 0.5
    assert r.error is None and not r.alive
    with pytest.raises(ProcessLookupError):
        os.kill(child_pid, 0)


def test_live_synthetic_rest_per_cycle():
    spec = SyntheticSpec(SceneConfig(fps=30.0), SineLift(20.0, 1.0, dx_per_dy=0.0))
    with TrackerRunner(spec, tag_size_mm=25.0, keep_truth=True) as r:
        pts = r.wait_for(20, timeout_s=15)
        r.set_rest(at_t_s=pts[-1].t_s + 0.2)
        pts2 = r.wait_for(12, timeout_s=15)
    assert len(pts) >= 20 and len(pts2) >= 12
    ts = [p.t_s for p in pts + pts2]
    assert ts == sorted(ts) and len(set(ts)) == len(ts)
    first_truth = r.truth[pts[0].index]
    for p in pts:
        assert abs(p.dy_mm - (r.truth[p.index][1] - first_truth[1])) < 1.0
    rest_pt = next(p for p in pts2 if p.t_s >= pts[-1].t_s + 0.2)
    assert rest_pt.dy_mm == 0.0
    rest_truth = r.truth[rest_pt.index][1]
    later = [p for p in pts2 if p.index > rest_pt.index]
    assert later and all(abs(p.dy_mm - (r.truth[p.index][1] - rest_truth)) < 1.0 for p in later)


def test_video_file_in_child(tmp_path):
    from smatui.vision.cameras import SyntheticCamera, record_synthetic_video

    cam = SyntheticCamera(SceneConfig(), SineLift(10.0, 0.5))
    record_synthetic_video(tmp_path / "v.avi", cam, 15)
    with TrackerRunner(
        VideoSpec(str(tmp_path / "v.avi"), realtime=False), tag_size_mm=25.0, intrinsics=cam.intrinsics
    ) as r:
        pts = r.wait_for(100, timeout_s=15)
    assert r.ended and r.error is None
    assert [p.index for p in pts] == list(range(15)) and all(p.detected for p in pts)


def test_open_failure_raises_one_line():
    with pytest.raises(TrackingError, match="cannot open camera 97") as err:
        TrackerRunner(VideoSpec(97), tag_size_mm=25.0).start()
    assert "\n" not in str(err.value)


def test_child_crash_is_reported_not_raised():
    r = TrackerRunner(SyntheticSpec(SceneConfig(), live=False), tag_size_mm=25.0).start()
    try:
        os.kill(r.pid, signal.SIGKILL)
        deadline = time.monotonic() + 5
        while r.alive and time.monotonic() < deadline:
            time.sleep(0.02)
        assert r.poll() == []
        assert r.error is not None and "tracking process died" in r.error
    finally:
        r.stop()


def test_pause_and_resume_live_tracking():
    with TrackerRunner(SyntheticSpec(SceneConfig(fps=30.0)), tag_size_mm=25.0) as r:
        assert len(r.wait_for(5, timeout_s=10)) >= 5
        r.pause()
        t_pause = time.perf_counter() - r.epoch_perf_s
        time.sleep(0.5)
        late = r.poll()
        assert all(p.t_s < t_pause for p in late)  # frames taken before the pause only
        r.resume()
        again = r.wait_for(3, timeout_s=10)
        assert len(again) >= 3 and all(p.t_s > t_pause for p in again)


ORPHAN = """
import os, sys
from smatui.vision.cameras import SceneConfig
from smatui.vision.runner import SyntheticSpec, TrackerRunner
if __name__ == "__main__":
    r = TrackerRunner(SyntheticSpec(SceneConfig()), tag_size_mm=25.0).start()
    print(r.pid, flush=True)
    os._exit(0)  # killed without stop(): no atexit, no cleanup
"""


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_child_ends_when_parent_is_killed(vh, tmp_path):
    script = tmp_path / "orphan.py"
    script.write_text(ORPHAN)
    r = vh.run_python(f"import runpy; runpy.run_path({str(script)!r}, run_name='__main__')")
    assert r.returncode == 0, r.stderr
    pid = int(r.stdout.split()[0])
    deadline = time.monotonic() + 5
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(pid)
