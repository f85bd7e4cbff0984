"""A short rendered video with known motion, read back through cv2.VideoCapture and tracked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smatui.vision.cameras import (
    CameraError,
    SceneConfig,
    SineLift,
    SyntheticCamera,
    VideoSource,
    record_synthetic_video,
    write_video,
)
from smatui.vision.tracker import Tracker

GAPS = ((0.39, 0.49), (0.99, 1.02))  # tag hidden: frames 12-14 and 30 at 30 fps


@pytest.fixture(scope="module")
def lift_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "lift.avi"
    cam = SyntheticCamera(SceneConfig(distance_mm=400.0, seed=11), SineLift(25.0, 1.2, gaps=GAPS))
    truth = record_synthetic_video(path, cam, 45)
    return path, truth


def test_video_round_trip_tracks_known_motion(lift_video, vh):
    path, truth = lift_video
    with VideoSource(path) as src:
        assert (src.width, src.height, src.fps) == (640, 480, 30.0)
        assert src.frame_count == 45
        frames = []
        while (f := src.read()) is not None:
            frames.append(f)
    assert [f.index for f in frames] == list(range(45))
    assert frames[3].t_s == pytest.approx(0.1)
    cam_intr = SceneConfig().intrinsics
    with Tracker(25.0, cam_intr) as tr:
        points = [tr.process(f) for f in frames]
    missing = [p.index for p in points if not p.detected]
    assert missing == [i for i, t in enumerate(truth) if t is None] == [12, 13, 14, 30]
    for i in missing:
        assert math.isnan(points[i].dx_mm) and math.isnan(points[i].dy_mm)
    errs = [(p.dx_mm - t[0], p.dy_mm - t[1]) for p, t in zip(points, truth) if t is not None]
    assert vh.rms(errs) < 0.5
    peak = np.nanmax([p.dy_mm for p in points])
    assert peak == pytest.approx(max(t[1] for t in truth if t), abs=0.5)


def test_write_video_gray_and_color(tmp_path):
    gray = [np.full((48, 64), v, np.uint8) for v in (0, 100, 200)]
    assert write_video(tmp_path / "g.avi", gray, 10) == 3
    color = [np.dstack([g, g, g]) for g in gray]
    assert write_video(tmp_path / "c.avi", color, 10) == 3
    with VideoSource(tmp_path / "g.avi", gray=True) as src:
        means = [int(round(src.read().image.mean())) for _ in range(3)]
        assert src.read() is None
    assert means == pytest.approx([0, 100, 200], abs=3)


def test_open_errors_are_one_line(tmp_path):
    with pytest.raises(CameraError, match="not found: check the path"):
        VideoSource(tmp_path / "none.avi")
    bad = tmp_path / "notes.avi"
    bad.write_text("not a video\n")
    with pytest.raises(CameraError, match="OpenCV cannot read it") as err:
        VideoSource(bad)
    assert "\n" not in str(err.value)
    with pytest.raises(CameraError, match="cannot open camera 97") as err:
        VideoSource(97)
    assert "\n" not in str(err.value)
    with pytest.raises(CameraError, match="cannot write video"):
        write_video(tmp_path / "nodir" / "x.avi", [np.zeros((8, 8), np.uint8)], 10)
