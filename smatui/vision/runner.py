"""Tracking in its own process, so detection cannot delay the control loop's periods.

The child process (multiprocessing, spawn context) owns the camera and the detector: frames never
cross the process boundary, only small observation tuples come back through a queue. The parent
keeps the rest pose bookkeeping (``RestTracker``, microseconds per frame), so ``set_rest`` at the
start of a cycle acts on exact frame timestamps. A crash in the detector's C library kills only the
child: ``poll()`` then reports ``error`` and the loop carries on without displacement.

Sources (picklable specs):
* ``VideoSpec(0)`` / ``VideoSpec("lift.avi")``: a camera or a video file (paced to its fps).
* ``SyntheticSpec(config, motion=None, live=True)``: the synthetic camera rendering at
  ``config.fps`` in real time, the tip from ``motion(t_s)`` or from ``set_tip(dx, dy)``;
  with ``live=False`` it renders one frame per ``submit(t_s, dx, dy)`` (for simulations on a
  virtual clock, deterministic).

Time base: frame ``t_s = time.perf_counter() - epoch_perf_s`` (perf_counter is system-wide
monotonic on Linux). To share the loop's clock pass ``epoch_perf_s = time.perf_counter() - clock.now()``.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import signal
import sys
import time
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess
from typing import Any

from ..core.errors import SmatuiError
from ..core.limits import check
from .calibration import CameraIntrinsics
from .cameras import Motion, SceneConfig, SyntheticCamera, VideoSource
from .tracker import RestTracker, TagDetector, TagObservation, TrackPoint


class TrackingError(SmatuiError):
    """The tracking process could not start or stopped; the message says what to do."""


@dataclass(frozen=True)
class VideoSpec:
    source: int | str  # device index or video file path
    realtime: bool = True  # pace a file to its fps, as a camera would deliver it
    width: int | None = None
    height: int | None = None
    fps: float | None = None


@dataclass(frozen=True)
class SyntheticSpec:
    config: SceneConfig = field(default_factory=SceneConfig)
    motion: Motion | None = None  # must be picklable (module-level callable or dataclass, e.g. SineLift)
    live: bool = True


@dataclass(frozen=True)
class _Config:
    tag_size_mm: float
    quad_decimate: float
    epoch_perf_s: float
    nice: int


class _EpochClock:
    def __init__(self, epoch_perf_s: float) -> None:
        self.epoch = epoch_perf_s

    def now(self) -> float:
        return time.perf_counter() - self.epoch


def _obs_to_tuple(o: TagObservation) -> tuple:
    return (o.tag_id, o.px, o.py, o.corners_px, o.R, o.t_mm, o.decision_margin, o.hamming, o.pose_err)


def _obs_from_tuple(t: tuple) -> TagObservation:
    return TagObservation(*t)


def _worker(spec, cfg: _Config, intr: CameraIntrinsics | None, cmd_q, out_q, tip, stop, paused) -> None:
    """Child process: open source and detector, then detect frame after frame until told to stop."""
    try:
        # A real-time policy of the loop's process is inherited through spawn: drop it, then go below
        # normal priority, so the control loop wins the CPU whenever both want it.
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.nice(cfg.nice)
    except (OSError, AttributeError):
        pass
    # Ctrl+C reaches the whole process group: the parent decides when tracking ends (stop()).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    clock = _EpochClock(cfg.epoch_perf_s)
    source: VideoSource | SyntheticCamera | None = None
    detector = None
    try:
        try:
            if isinstance(spec, VideoSpec):
                source = VideoSource(
                    spec.source, clock=clock, gray=True, width=spec.width, height=spec.height, fps=spec.fps
                )
            else:
                source = SyntheticCamera(spec.config, spec.motion)
            intr = intr or (
                source.intrinsics
                if isinstance(source, SyntheticCamera)
                else CameraIntrinsics.default_for(source.width, source.height)
            )
            intr = intr.for_size(source.width, source.height)
            detector = TagDetector(quad_decimate=cfg.quad_decimate)
        except Exception as exc:  # noqa: BLE001 - reported to the parent as one line
            out_q.put(("error", _one_line(exc)))
            return
        out_q.put(("ready", source.width, source.height, source.fps, intr))
        _loop(spec, cfg, intr, source, detector, clock, cmd_q, out_q, tip, stop, paused)
    except Exception as exc:  # noqa: BLE001
        out_q.put(("error", f"tracking stopped: {_one_line(exc)}"))
    finally:
        if detector is not None:
            detector.close()
        if source is not None:
            source.close()


def _loop(spec, cfg, intr, source, detector, clock, cmd_q, out_q, tip, stop, paused) -> None:
    dropped = 0
    parent = os.getppid()

    def running() -> bool:
        # Also end when the parent is gone (killed without stop()): never track for nobody.
        return not stop.is_set() and os.getppid() == parent

    def emit(index: int, t_s: float, image, truth=None) -> None:
        nonlocal dropped
        obs = [_obs_to_tuple(o) for o in detector.detect(image, intr, cfg.tag_size_mm)]
        try:
            out_q.put_nowait(("frame", index, t_s, obs, truth, dropped))
        except queue.Full:  # the parent has not polled for minutes: keep going, count the loss
            dropped += 1

    index = 0
    if isinstance(spec, SyntheticSpec) and not spec.live:
        while running():
            try:
                cmd = cmd_q.get(timeout=0.1)
            except queue.Empty:
                continue
            if cmd is None:
                return
            t_s, dx, dy, rot = cmd
            tipstate = None if dx is None else (dx, dy, rot)
            frame = source.render_tip(tipstate, t_s=t_s, index=index)
            emit(index, t_s, frame.image, source.last_truth)
            index += 1
        return
    if isinstance(spec, SyntheticSpec):
        period = 1.0 / source.fps
        t_next = clock.now()
        while running():
            now = clock.now()
            if now < t_next:
                time.sleep(min(t_next - now, 0.05))
                continue
            late_periods = int((now - t_next) // period)  # a camera drops frames it could not deliver
            t_next += (late_periods + 1) * period
            if paused.is_set():
                continue
            if spec.motion is not None:
                tipstate = spec.motion(now)
            else:
                with tip.get_lock():
                    hidden, dx, dy, rot = tip[:]
                tipstate = None if hidden else (dx, dy, rot)
            frame = source.render_tip(tipstate, t_s=now, index=index)
            emit(index, now, frame.image, source.last_truth)
            index += 1
        return
    # Camera or video file.
    t_start = clock.now()
    while running():
        if paused.is_set() and source.is_file:
            time.sleep(0.05)
            t_start += 0.05  # a paused video resumes where it stopped, still paced
            continue
        frame = source.read()
        if frame is None:
            out_q.put(("eof", index))
            return
        if paused.is_set() and not source.is_file:
            continue  # keep reading so the camera's buffer stays fresh, but spend no CPU on it
        t_s = frame.t_s
        if source.is_file:
            t_s = t_start + frame.t_s
            if spec.realtime:
                wait = t_s - clock.now()
                if wait > 0:
                    time.sleep(wait)
        emit(frame.index, t_s, frame.image)
        index += 1


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else exc.__class__.__name__


@contextlib.contextmanager
def _real_stdio():
    """Spawning passes sys.stderr's descriptor on; under a TUI that captures output it has none (fileno -1),
    which multiprocessing refuses. Use the process's real streams while the child starts."""
    saved = sys.stdout, sys.stderr
    try:
        for name, real in (("stdout", sys.__stdout__), ("stderr", sys.__stderr__)):
            try:
                ok = getattr(sys, name).fileno() >= 0
            except (AttributeError, OSError, ValueError):
                ok = False
            if not ok:
                setattr(sys, name, real if real is not None else open(os.devnull, "w"))
        yield
    finally:
        sys.stdout, sys.stderr = saved


class TrackerRunner:
    """Runs camera and detector in a child process; the parent polls ``TrackPoint``s.

    ``poll()`` never blocks and never raises: read ``error`` to learn that tracking stopped.
    Always ``stop()`` (or use ``with``): it ends the child and releases the detector there."""

    def __init__(
        self,
        source: VideoSpec | SyntheticSpec,
        *,
        tag_size_mm: float,
        intrinsics: CameraIntrinsics | None = None,
        tag_id: int | None = None,
        quad_decimate: float = 2.0,
        epoch_perf_s: float | None = None,
        nice: int = 10,
        max_queue: int = 3000,
        keep_truth: bool = False,
    ) -> None:
        if not tag_size_mm > 0:
            raise ValueError("tag size must be positive (mm)")
        check("tag_size_mm", tag_size_mm, "tag size")
        check("quad_decimate", quad_decimate, "quad_decimate")  # before a worker hands it to the C library
        self.spec = source
        self.tag_size_mm = float(tag_size_mm)
        self._cfg = _Config(
            float(tag_size_mm),
            float(quad_decimate),
            time.perf_counter() if epoch_perf_s is None else float(epoch_perf_s),
            int(nice),
        )
        self._intr_given = intrinsics
        self.intrinsics: CameraIntrinsics | None = intrinsics
        self.rest = RestTracker(intrinsics, tag_id)
        self._ctx = mp.get_context("spawn")
        with _real_stdio():  # the first queue starts multiprocessing's resource tracker, a process too
            self._cmd_q = self._ctx.Queue()
            self._out_q = self._ctx.Queue(maxsize=max_queue)
            self._tip = self._ctx.Array("d", [0.0, 0.0, 0.0, 0.0])  # hidden flag, dx, dy, rot
            self._stop = self._ctx.Event()
        self._paused = self._ctx.Event()
        self._proc: BaseProcess | None = None
        self.error: str | None = None
        self.ended = False  # a video file reached its end
        self.width = self.height = None
        self.fps: float | None = None
        self.dropped = 0  # results lost because nobody polled for a long time
        # Synthetic source: the true tip per frame index (None: hidden), for tests and benchmarks.
        self.truth: dict[int, Any] | None = {} if keep_truth else None

    @property
    def pid(self) -> int | None:
        """Process id of the tracking process while it runs."""
        return None if self._proc is None else self._proc.pid

    @property
    def epoch_perf_s(self) -> float:
        return self._cfg.epoch_perf_s

    # -- life cycle
    def start(self, timeout_s: float = 30.0) -> TrackerRunner:
        """Start the child and wait until its camera and detector are ready; raises TrackingError."""
        if self._proc is not None:
            raise RuntimeError("tracking already started")
        self._stop.clear()
        self._paused.clear()
        self.error, self.ended = None, False
        self._proc = self._ctx.Process(
            target=_worker,
            name="smatui-tracker",
            daemon=True,
            args=(
                self.spec,
                self._cfg,
                self._intr_given,
                self._cmd_q,
                self._out_q,
                self._tip,
                self._stop,
                self._paused,
            ),
        )
        self._proc.start()
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                msg = self._out_q.get(timeout=0.1)
            except queue.Empty:
                if not self._proc.is_alive():
                    code = self._proc.exitcode
                    self.stop()
                    raise TrackingError(
                        f"tracking process ended at start (exit code {code}): check the camera and try again"
                    ) from None
                if time.monotonic() > deadline:
                    self.stop()
                    raise TrackingError(
                        f"tracking did not start within {timeout_s:g} s: check the camera and try again"
                    ) from None
                continue
            if msg[0] == "error":
                self.stop()
                raise TrackingError(msg[1])
            _, self.width, self.height, self.fps, self.intrinsics = msg
            self.rest.intrinsics = self.intrinsics
            return self

    def stop(self, timeout_s: float = 5.0) -> None:
        proc = self._proc
        if proc is None:
            return
        self._stop.set()
        try:
            self._cmd_q.put_nowait(None)
        except Exception:  # noqa: BLE001
            pass
        deadline = time.monotonic() + timeout_s
        while proc.is_alive() and time.monotonic() < deadline:
            self._drain(0.05)  # a child cannot exit while its queue still holds undelivered items
        if proc.is_alive():
            proc.terminate()
        proc.join(1.0)
        self._drain(0.0)
        self._proc = None

    def __enter__(self) -> TrackerRunner:
        if self._proc is None:
            self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def pause(self) -> None:
        """Live sources: stop tracking frames (a camera is still read, a video file waits)."""
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    # -- inputs
    def set_tip(self, dx_mm: float | None, dy_mm: float | None = None, rot_deg: float = 0.0) -> None:
        """Live synthetic source without motion: where the tip is now (None hides the tag)."""
        with self._tip.get_lock():
            if dx_mm is None:
                self._tip[0] = 1.0
            else:
                self._tip[:] = [0.0, float(dx_mm), float(dy_mm or 0.0), float(rot_deg)]

    def submit(self, t_s: float, dx_mm: float | None, dy_mm: float | None = None, rot_deg: float = 0.0) -> None:
        """Synthetic source with ``live=False``: render and track one frame at ``t_s``."""
        self._cmd_q.put((float(t_s), None if dx_mm is None else float(dx_mm), float(dy_mm or 0.0), float(rot_deg)))

    def set_rest(self, at_t_s: float | None = None) -> None:
        """The first detection at or after ``at_t_s`` (None: the next one) becomes the rest pose."""
        self.rest.set_rest(at_t_s)

    # -- outputs
    def poll(self, timeout_s: float = 0.0) -> list[TrackPoint]:
        """All results that have arrived (waits up to ``timeout_s`` for the first one)."""
        points = self._drain(timeout_s)
        if self.error is None and self._proc is not None and not self._proc.is_alive():
            points += self._drain(0.05)  # what it sent just before it ended
        if self.error is None and self._proc is not None and not self._proc.is_alive() and not self.ended:
            self.error = (
                f"tracking process died (exit code {self._proc.exitcode}): "
                "displacement is missing from here on; restart tracking"
            )
        return points

    def _drain(self, timeout_s: float) -> list[TrackPoint]:
        points: list[TrackPoint] = []
        block = timeout_s > 0
        while True:
            try:
                msg = self._out_q.get(timeout=timeout_s) if block else self._out_q.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):
                return points
            block = False
            kind = msg[0]
            if kind == "frame":
                _, index, t_s, obs, truth, self.dropped = msg
                if self.truth is not None:
                    self.truth[index] = truth
                points.append(self.rest.update(t_s, index, [_obs_from_tuple(o) for o in obs]))
            elif kind == "eof":
                self.ended = True
            elif kind == "error":
                self.error = msg[1]
            # "ready" after start: ignore

    def wait_for(self, n_points: int, timeout_s: float = 10.0) -> list[TrackPoint]:
        """Collect at least ``n_points`` results (or all until timeout / end of video)."""
        points: list[TrackPoint] = []
        deadline = time.monotonic() + timeout_s
        while len(points) < n_points and time.monotonic() < deadline:
            points += self.poll(0.05)
            if self.error or (self.ended and self._out_q.empty()):
                points += self.poll(0.0)
                break
        return points
