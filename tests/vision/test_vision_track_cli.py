"""`smatui track` contract: table, --json frames with nulls for missing, exit 2 on bad input.

Each case runs in a fresh interpreter: that also proves the process exits with 0 after making a
detector (pupil-apriltags' own release order used to kill it with SIGSEGV at exit)."""

from __future__ import annotations

import json

import pytest

from smatui.vision.calibration import save_calibration
from smatui.vision.cameras import SceneConfig, SineLift, SyntheticCamera, record_synthetic_video

CLI = """
import sys
from smatui.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    cam = SyntheticCamera(SceneConfig(seed=4), SineLift(15.0, 0.8, gaps=((0.3, 0.36),)))
    truth = record_synthetic_video(d / "lift.avi", cam, 20)
    calib = save_calibration(cam.intrinsics, d / "cam.json")
    return d / "lift.avi", calib, truth


def test_json_contract(video, vh):
    path, calib, truth = video
    r = vh.run_python(CLI, "track", str(path), "--tag-size-mm", "25", "--camera-calib", str(calib), "--json")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    out = json.loads(r.stdout)
    frames = out["frames"]
    assert len(frames) == 20 and out["tag_id"] == 0 and out["warnings"] == []
    for f in frames:
        assert {"t_s", "tag_id", "dx_mm", "dy_mm", "px", "py"} <= f.keys()
        assert f["tag_id"] == 0
    missing = [i for i, f in enumerate(frames) if f["dx_mm"] is None]
    assert missing == [i for i, t in enumerate(truth) if t is None] == [9, 10]
    assert all(frames[i]["dy_mm"] is None and frames[i]["px"] is None for i in missing)
    assert frames[0]["dx_mm"] == 0.0 and frames[1]["t_s"] == pytest.approx(1 / 30, abs=1e-5)
    errs = [(f["dx_mm"] - t[0], f["dy_mm"] - t[1]) for f, t in zip(frames, truth) if t is not None]
    assert vh.rms(errs) < 0.5


def test_table_and_default_intrinsics_warning(video, vh):
    path, _, _ = video
    r = vh.run_python(CLI, "track", str(path), "--tag-size-mm", "25")
    assert r.returncode == 0, r.stderr
    assert "warning: camera not calibrated" in r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].split() == ["t_s", "tag", "dx_mm", "dy_mm", "px", "py"]
    assert len(lines) == 1 + 20 + 1
    assert lines[10].split()[2:] == ["-", "-", "-", "-"]  # frame 9: hidden
    assert "seen in 18, missing in 2" in lines[-1]


def test_other_tag_id_is_never_seen(video, vh):
    path, calib, _ = video
    r = vh.run_python(
        CLI, "track", str(path), "--tag-size-mm", "25", "--camera-calib", str(calib), "--tag-id", "9", "--json"
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["n_detected"] == 0 and all(f["dx_mm"] is None for f in out["frames"])
    assert "no tag36h11 tag with id 9" in r.stderr


@pytest.mark.parametrize(
    "argv,message",
    [
        (["track", "MISSING.avi", "--tag-size-mm", "25"], "not found"),
        (["track", "VIDEO", "--tag-size-mm", "0"], "--tag-size-mm: 0 mm is out of range: use 1 to 1000 mm"),
        (["track", "VIDEO", "--tag-size-mm", "25", "--camera-calib", "MISSING.json"], "calibration file"),
        (["track", "CALIB", "--tag-size-mm", "25"], "OpenCV cannot read it"),
    ],
)
def test_bad_input_exit_2_one_line(video, vh, argv, message):
    path, calib, _ = video
    argv = [str(path) if a == "VIDEO" else str(calib) if a == "CALIB" else a for a in argv]
    r = vh.run_python(CLI, *argv)
    assert r.returncode == 2
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert r.stdout == ""
