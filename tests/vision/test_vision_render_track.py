"""Synthetic frames through the detector: conventions, accuracy at realistic distances, missing tags."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smatui.vision.calibration import CameraIntrinsics
from smatui.vision.cameras import SceneConfig, SyntheticCamera, tag36h11_image
from smatui.vision.tracker import RestTracker, TagDetector, Tracker


@pytest.fixture(scope="module")
def detector():
    with TagDetector() as d:
        yield d


def test_opencv_tag_turned_to_canonical_orientation(detector):
    cam = SyntheticCamera(SceneConfig(tilt_x_deg=0.0, tilt_y_deg=0.0, tag_id=7))
    obs = detector.detect(cam.render(0, 0).image, cam.intrinsics, 25.0)
    assert [o.tag_id for o in obs] == [7]
    o = obs[0]
    # AprilTag corner order on an upright canonical tag: lower-left, lower-right, upper-right, upper-left.
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = o.corners_px
    assert x0 < o.px < x1 and y0 > o.py and y2 < o.py and x3 < o.px
    # Upright tag seen head-on: pose is the identity (a 180-degree-rotated tag would give yaw 180).
    assert np.allclose(o.R, np.eye(3), atol=0.08)


def test_tag_image_has_black_border():
    img = tag36h11_image(0, cell_px=4)
    assert img.shape == (32, 32)
    assert img[0].max() == 0 and img[:, -1].max() == 0
    with pytest.raises(ValueError):
        tag36h11_image(100000)


def test_pixel_centre_in_opencv_convention(detector, vh):
    # pupil-apriltags reports +0.5 px; the detector converts, so errors stay well under half a pixel.
    cam = SyntheticCamera(SceneConfig(noise_sigma=0.0))
    errs = []
    for i, (dx, dy) in enumerate([(0, 0), (3.3, 7.1), (-4.2, 15.5), (6.0, 27.0)]):
        o = detector.detect(cam.render(dx, dy, index=i).image, cam.intrinsics, 25.0)[0]
        u, v = cam.tag_center_px(dx, dy)
        errs.append((o.px - u, o.py - v))
    assert vh.rms(errs) < 0.25
    assert abs(np.mean(errs)) < 0.2


@pytest.mark.parametrize("distance_mm,tag_mm", [(300.0, 20.0), (450.0, 25.0)])
def test_displacement_rms_under_half_mm(detector, vh, distance_mm, tag_mm):
    cam = SyntheticCamera(SceneConfig(distance_mm=distance_mm, tag_size_mm=tag_mm, seed=3))
    rest = RestTracker(cam.intrinsics)
    assert rest.update(0.0, 0, detector.detect(cam.render(0, 0).image, cam.intrinsics, tag_mm)).dy_mm == 0.0
    rng = np.random.default_rng(5)
    errs = []
    for i in range(1, 31):
        dx, dy = rng.uniform(-6, 10), rng.uniform(-5, 35)
        f = cam.render(dx, dy, rot_deg=rng.uniform(-10, 10), index=i, t_s=i / 30)
        p = rest.update(f.t_s, i, detector.detect(f.image, cam.intrinsics, tag_mm))
        assert p.detected
        errs.append((p.dx_mm - dx, p.dy_mm - dy))
    assert vh.rms(errs) < 0.5
    # the figures must follow the motion, not sit near zero
    assert max(abs(e[1]) for e in errs) < 1.0


def test_missing_frames_are_nan_never_zero(detector):
    cam = SyntheticCamera(SceneConfig())
    with Tracker(25.0, cam.intrinsics) as tr:
        first = tr.process(cam.render(0, 0, index=0))
        hidden = tr.process(cam.render(5, 10, occluded=True, index=1))
        blank = tr.process(cam.render_blank(index=2))
        back = tr.process(cam.render(5, 10, index=3))
    assert first.detected and first.dx_mm == 0.0
    for p in (hidden, blank):
        assert not p.detected
        assert all(math.isnan(v) for v in (p.dx_mm, p.dy_mm, p.px, p.py))
        d = p.to_json()
        assert d["dx_mm"] is None and d["dy_mm"] is None and d["px"] is None
        assert d["tag_id"] == 0
    assert back.detected and abs(back.dy_mm - 10) < 0.5


def test_rest_reset_per_cycle(detector):
    cam = SyntheticCamera(SceneConfig())
    intr = cam.intrinsics
    rt = RestTracker(intr)

    def step(i, dy):
        f = cam.render(0, dy, index=i, t_s=i * 0.2)
        return rt.update(f.t_s, i, detector.detect(f.image, intr, 25.0))

    assert step(0, 0).dy_mm == 0.0
    assert abs(step(1, 12).dy_mm - 12) < 0.3
    rt.set_rest(at_t_s=0.6)  # next cycle starts at 0.6 s, the limb has not come back fully (4 mm)
    assert abs(step(2, 8).dy_mm - 8) < 0.3  # before the cycle start: still the old rest
    assert step(3, 4).dy_mm == 0.0  # t = 0.6 s: the new rest
    assert abs(step(4, 14).dy_mm - 10) < 0.3
    rt.set_rest()  # the next detection
    assert step(5, 14).dy_mm == 0.0


def test_no_rest_gives_pixels_but_no_mm(detector):
    cam = SyntheticCamera(SceneConfig())
    rt = RestTracker(cam.intrinsics, auto_rest=False)
    p = rt.update(0.0, 0, detector.detect(cam.render(0, 0).image, cam.intrinsics, 25.0))
    assert p.detected and math.isfinite(p.px) and math.isnan(p.dx_mm)


def test_tag_id_filter_ignores_other_tags(detector):
    cam = SyntheticCamera(SceneConfig(tag_id=3))
    rt = RestTracker(cam.intrinsics, tag_id=5)
    p = rt.update(0.0, 0, detector.detect(cam.render(0, 0).image, cam.intrinsics, 25.0))
    assert not p.detected and p.tag_id == 5


def test_rendering_is_seeded_and_deterministic():
    a = SyntheticCamera(SceneConfig(seed=1)).render(2, 3, index=4).image
    b = SyntheticCamera(SceneConfig(seed=1)).render(2, 3, index=4).image
    c = SyntheticCamera(SceneConfig(seed=2)).render(2, 3, index=4).image
    d = SyntheticCamera(SceneConfig(seed=1)).render(2, 3, index=5).image
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, d)
    assert a.dtype == np.uint8 and a.shape == (480, 640)


def test_synthetic_camera_read_follows_motion_and_set_tip():
    cam = SyntheticCamera(SceneConfig(fps=10.0), motion=lambda t: (0.0, 10 * t, 0.0))
    f0, f1 = cam.read(), cam.read()
    assert (f0.index, f1.index) == (0, 1) and f1.t_s == pytest.approx(0.1)
    assert cam.last_truth == pytest.approx((0.0, 1.0, 0.0))
    held = SyntheticCamera(SceneConfig())
    held.set_tip(1.0, 2.0)
    held.read()
    assert held.last_truth == (1.0, 2.0, 0.0)
    held.set_tip(None)
    held.read()
    assert held.last_truth is None


def test_default_intrinsics_warn_and_scale():
    d = CameraIntrinsics.default_for(640, 480)
    assert d.is_default and "not calibrated" in d.warning
    assert CameraIntrinsics.from_fov(640, 480, 60).warning is None
    s = d.for_size(1280, 960)
    assert s.fx == pytest.approx(2 * d.fx) and s.cx == pytest.approx(639.5)
