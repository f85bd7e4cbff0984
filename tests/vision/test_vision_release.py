"""pupil-apriltags detectors released in the C library's order; processes exit cleanly; no Textual."""

from __future__ import annotations

import numpy as np

from smatui.vision.tracker import TagDetector, release_detector


def test_release_is_idempotent_and_disarms_del():
    from pupil_apriltags import Detector

    d = Detector(families="tag36h11")
    release_detector(d)
    assert d.tag_detector_ptr is None and d.tag_families == {}
    release_detector(d)  # twice is harmless
    del d


def test_release_order_detector_before_families():
    # The order is what prevents the crash (upstream issue #46): check it on a recording stand-in.
    calls = []

    class Fn:
        def __init__(self, name):
            self.name, self.restype = name, "unset"

        def __call__(self, arg):
            calls.append((self.name, arg, self.restype))

    class Lib:
        def __getattr__(self, name):
            fn = Fn(name)
            setattr(self, name, fn)
            return fn

    class Fake:
        libc = Lib()
        tag_detector_ptr = "det*"
        tag_families = {"tag36h11": "fam36*", "tag25h9": "fam25*"}

    fake = Fake()
    release_detector(fake)
    assert calls == [
        ("apriltag_detector_destroy", "det*", None),
        ("tag36h11_destroy", "fam36*", None),
        ("tag25h9_destroy", "fam25*", None),
    ]
    assert fake.tag_detector_ptr is None and fake.tag_families == {}


def test_tag_detector_close_then_use_fails_cleanly():
    td = TagDetector()
    td.close()
    td.close()
    from smatui.vision.calibration import CameraIntrinsics

    try:
        td.detect(np.zeros((48, 64), np.uint8), CameraIntrinsics.default_for(64, 48), 10.0)
    except RuntimeError as exc:
        assert "after close" in str(exc)
    else:
        raise AssertionError("detect after close must fail")


EXIT_SCRIPT = """
import numpy as np
from smatui.vision.cameras import SyntheticCamera
from smatui.vision.tracker import TagDetector, Tracker
cam = SyntheticCamera()
dets = [TagDetector() for _ in range(3)]          # left for the atexit release
with Tracker(25.0, cam.intrinsics) as tr:
    assert tr.process(cam.render(0, 5)).detected
keep = TagDetector(); keep.close()
print("done")
"""


def test_processes_exit_zero_after_detecting(vh):
    # Without the release order of FACTS.md about 1 run in 4 died with SIGSEGV (139) at exit.
    codes = [vh.run_python(EXIT_SCRIPT) for _ in range(6)]
    assert [(c.returncode, c.stdout.strip()) for c in codes] == [(0, "done")] * 6, [c.stderr[-300:] for c in codes]


def test_vision_imports_no_textual(vh):
    code = (
        "import sys, smatui.vision.cameras, smatui.vision.tracker, smatui.vision.calibration, "
        "smatui.vision.runner, smatui.vision.video_track, smatui.vision.board_calib; "
        "print([m for m in sys.modules if m.split('.')[0] in ('textual', 'rich')])"
    )
    r = vh.run_python(code)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr
