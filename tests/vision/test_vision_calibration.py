"""Checkerboard calibration on rendered views with known intrinsics; save, load, reuse."""

from __future__ import annotations

import json

import pytest

from smatui.vision.calibration import CalibrationError, CameraIntrinsics, calibrate, load_calibration, save_calibration
from smatui.vision.cameras import SceneConfig, SyntheticCamera
from smatui.vision.tracker import Tracker


@pytest.fixture(scope="module")
def calibrated(vh):
    true = CameraIntrinsics(fx=700.0, fy=702.0, cx=326.0, cy=236.0, width=640, height=480)
    return true, calibrate(vh.board_views(true, n=10), (9, 6), 20.0)


def test_calibration_recovers_focal_length(calibrated):
    true, got = calibrated
    assert got.fx == pytest.approx(true.fx, rel=0.02)
    assert got.fy == pytest.approx(true.fy, rel=0.02)
    assert got.cx == pytest.approx(true.cx, abs=6) and got.cy == pytest.approx(true.cy, abs=6)
    assert got.n_views == 10 and got.rms_px < 0.5
    assert not got.is_default and got.warning is None


def test_save_load_round_trip(calibrated, tmp_path):
    _, got = calibrated
    path = save_calibration(got, tmp_path / "cam.json")
    back = load_calibration(path)
    assert back.matrix.tolist() == got.matrix.tolist()
    assert back.dist == got.dist and (back.width, back.height) == (640, 480)
    assert back.source == str(path)
    assert json.loads(path.read_text())["format"] == "smatui-camera-calibration"


def test_loaded_calibration_is_used_by_tracker(calibrated, tmp_path):
    # A camera whose focal length is not the default guess: mm come out right only with the calibration.
    _, got = calibrated
    path = save_calibration(got, tmp_path / "cam.json")
    cfg = SceneConfig(hfov_deg=49.1)  # fx = 700 px at 640 wide
    cam = SyntheticCamera(cfg)
    assert cam.intrinsics.fx == pytest.approx(700, rel=0.01)
    with Tracker(25.0, load_calibration(path)) as tr:
        tr.process(cam.render(0, 0, index=0))
        p = tr.process(cam.render(0, 20, index=1))
    assert p.dy_mm == pytest.approx(20, abs=0.4)


def test_too_few_views_and_bad_files(vh, tmp_path):
    true = CameraIntrinsics(fx=700.0, fy=700.0, cx=320.0, cy=240.0, width=640, height=480)
    with pytest.raises(CalibrationError, match="found in only 2 of 2 images, need 5"):
        calibrate(vh.board_views(true, n=2), (9, 6), 20.0)
    with pytest.raises(CalibrationError, match="not found"):
        load_calibration(tmp_path / "none.json")
    (tmp_path / "x.json").write_text("{oops")
    with pytest.raises(CalibrationError, match="cannot be read"):
        load_calibration(tmp_path / "x.json")
    (tmp_path / "y.json").write_text('{"fx": 1}')
    with pytest.raises(CalibrationError, match="not a smatui camera calibration"):
        load_calibration(tmp_path / "y.json")
    (tmp_path / "z.json").write_text('{"format": "smatui-camera-calibration", "fx": 1}')
    with pytest.raises(CalibrationError, match="missing or has a bad field"):
        load_calibration(tmp_path / "z.json")


def test_other_aspect_ratio_is_refused():
    with pytest.raises(CalibrationError, match="another aspect ratio"):
        CameraIntrinsics.default_for(640, 480).for_size(1280, 720)


def _calib_cli(argv):
    from smatui.cli import main

    return main(argv)


def test_camera_calib_cli_saves_reusable_file(vh, tmp_path, capsys):
    import cv2

    true = CameraIntrinsics(fx=650.0, fy=650.0, cx=318.0, cy=242.0, width=640, height=480)
    names = []
    for i, img in enumerate(vh.board_views(true, n=7, seed=3)):
        names.append(str(tmp_path / f"b{i}.png"))
        cv2.imwrite(names[-1], img)
    out = tmp_path / "cam.json"
    assert _calib_cli(["camera-calib", *names, "--board", "9x6", "--square-mm", "20", "--out", str(out)]) == 0
    assert "saved" in capsys.readouterr().out
    assert load_calibration(out).fx == pytest.approx(650, rel=0.02)
    assert _calib_cli(["camera-calib", names[0], "--board", "9by6", "--square-mm", "20", "--out", str(out)]) == 2
    assert "COLSxROWS" in capsys.readouterr().err
    assert _calib_cli(["camera-calib", *names[:2], "--board", "9x6", "--square-mm", "20", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "need 5" in err and len(err.strip().splitlines()) == 1
