"""AprilTag tracking: tag poses with pupil-apriltags, tip displacement in mm from a rest pose.

Three layers, each usable alone:
* ``TagDetector``: pupil-apriltags behind a safe release (``release_detector``), giving
  ``TagObservation``s in OpenCV's pixel convention with the pose in mm.
* ``RestTracker``: pure bookkeeping on observations: which tag, the rest pose (reset per cycle
  with ``set_rest``), displacement in mm; a frame without the tag gives NaN, never 0.
* ``Tracker``: both together for one process (offline tracking, tests). For a live rig use
  ``smatui.vision.runner.TrackerRunner``, which keeps detection out of the control loop's process.

Displacement: the tag centre's pixel position is cast as a ray onto the plane of the tag at rest
(from its pose), and expressed along the rest tag's own axes: dx to the tag's right, dy towards
the tag's top (mount the tag upright: dy is the lift), dz towards the camera. Using the ray rather
than each frame's pose translation keeps the pose's depth noise out of the in-plane figures.
"""

from __future__ import annotations

import atexit
import math
import weakref
from dataclasses import dataclass

import numpy as np

from ..core.limits import check
from .calibration import CalibrationError, CameraIntrinsics
from .cameras import Frame

NAN = float("nan")

# pupil-apriltags reports pixel centres at +0.5 relative to OpenCV (centre of pixel 0 at 0.0).
PUPIL_PIXEL_OFFSET = 0.5


# --------------------------------------------------------------------------------------------
# Safe release of pupil-apriltags detectors


def release_detector(det) -> None:
    """Free a ``pupil_apriltags.Detector`` in the C library's order; safe to call twice.

    pupil-apriltags 1.0.4's ``__del__`` destroys the tag families before the detector that still
    points at them (upstream issue #46), which kills processes with SIGSEGV at exit. Here: the
    detector first, then each family, then null the pointer so ``__del__`` does nothing."""
    ptr = getattr(det, "tag_detector_ptr", None)
    if ptr is None:
        return
    libc = det.libc
    libc.apriltag_detector_destroy.restype = None
    libc.apriltag_detector_destroy(ptr)
    for name, family in list(det.tag_families.items()):
        destroy = getattr(libc, f"{name}_destroy")
        destroy.restype = None
        destroy(family)
    det.tag_families = {}
    det.tag_detector_ptr = None


_LIVE: weakref.WeakSet[TagDetector] = weakref.WeakSet()


@atexit.register
def _release_all() -> None:
    # Release before interpreter teardown, while ctypes and the library are certainly still loaded.
    for d in list(_LIVE):
        d.close()


# --------------------------------------------------------------------------------------------
# Detection


@dataclass(frozen=True)
class TagObservation:
    """One tag in one frame. Pixels in OpenCV's convention; pose of the tag in camera mm."""

    tag_id: int
    px: float
    py: float
    corners_px: np.ndarray  # (4, 2): AprilTag order (lower-left, lower-right, upper-right, upper-left)
    R: np.ndarray  # (3, 3) tag axes in camera frame (x right, y down on the printed tag, z into it)
    t_mm: np.ndarray  # (3,) tag centre in camera frame, mm
    decision_margin: float
    hamming: int
    pose_err: float


class TagDetector:
    """pupil-apriltags detector for tag36h11 with safe release. Use as a context manager or call close()."""

    def __init__(
        self,
        families: str = "tag36h11",
        *,
        quad_decimate: float = 2.0,
        nthreads: int = 1,
        quad_sigma: float = 0.0,
        refine_edges: bool = True,
        max_hamming: int = 1,
        min_decision_margin: float = 20.0,
    ) -> None:
        from pupil_apriltags import Detector

        # The C library segfaults on some values (e.g. quad_decimate 400) and takes NaN: bound them here.
        if families != "tag36h11":
            raise ValueError(f"tag family {families!r} is not supported: smatui tracks tag36h11")
        quad_decimate = check("quad_decimate", quad_decimate, "quad_decimate")
        quad_sigma = check("quad_sigma", quad_sigma, "quad_sigma")
        nthreads = check("detector_threads", nthreads, "nthreads")
        self.max_hamming = max_hamming
        self.min_decision_margin = min_decision_margin
        self._det = Detector(
            families=families,
            nthreads=nthreads,
            quad_decimate=quad_decimate,
            quad_sigma=quad_sigma,
            refine_edges=int(refine_edges),
        )
        self._maps: tuple | None = None
        self._maps_key: tuple | None = None
        _LIVE.add(self)

    def detect(self, image: np.ndarray, intrinsics: CameraIntrinsics, tag_size_mm: float) -> list[TagObservation]:
        import cv2

        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        h, w = gray.shape
        intr = intrinsics.for_size(w, h)
        if intr.has_distortion:
            gray = self._undistort(gray, intr)
        if self._det is None:
            raise RuntimeError("TagDetector used after close()")
        o = PUPIL_PIXEL_OFFSET
        dets = self._det.detect(
            np.ascontiguousarray(gray),
            estimate_tag_pose=True,
            camera_params=(intr.fx, intr.fy, intr.cx + o, intr.cy + o),
            tag_size=tag_size_mm / 1000.0,
        )
        out = []
        for d in dets:
            if d.hamming > self.max_hamming or d.decision_margin < self.min_decision_margin:
                continue  # weak decodes are where false ids come from
            out.append(
                TagObservation(
                    tag_id=int(d.tag_id),
                    px=float(d.center[0] - o),
                    py=float(d.center[1] - o),
                    corners_px=np.asarray(d.corners, float) - o,
                    R=np.asarray(d.pose_R, float),
                    t_mm=np.asarray(d.pose_t, float).reshape(3) * 1000.0,
                    decision_margin=float(d.decision_margin),
                    hamming=int(d.hamming),
                    pose_err=float(d.pose_err),
                )
            )
        return out

    def _undistort(self, gray: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
        # Detect on an undistorted image (same K): the library's pose assumes a pinhole camera.
        import cv2

        key = (intr, gray.shape)
        if self._maps_key != key:
            K = intr.matrix
            self._maps = cv2.initUndistortRectifyMap(
                K, intr.dist_array, None, K, (gray.shape[1], gray.shape[0]), cv2.CV_16SC2
            )
            self._maps_key = key
        assert self._maps is not None  # made with its key above
        return cv2.remap(gray, self._maps[0], self._maps[1], cv2.INTER_LINEAR)

    def close(self) -> None:
        det, self._det = getattr(self, "_det", None), None
        if det is not None:
            release_detector(det)

    def __enter__(self) -> TagDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# Rest pose and displacement


@dataclass(frozen=True)
class RestPose:
    """The tag at rest: its plane (from the pose) and the point where its centre's ray meets it."""

    t_s: float
    t_mm: np.ndarray
    R: np.ndarray
    px: float
    py: float
    p_mm: np.ndarray  # rest centre on the rest plane, from the pixel ray (consistent with displacement)

    @classmethod
    def from_observation(cls, obs: TagObservation, t_s: float, intrinsics: CameraIntrinsics) -> RestPose:
        p = _ray_on_plane(obs.px, obs.py, intrinsics, obs.R[:, 2], obs.t_mm)
        return cls(t_s, obs.t_mm.copy(), obs.R.copy(), obs.px, obs.py, obs.t_mm.copy() if p is None else p)

    def displacement(self, obs: TagObservation, intrinsics: CameraIntrinsics) -> tuple[float, float, float]:
        """(dx, dy, dz) in mm of the tag centre from rest, along the rest tag's axes (dy: tag top)."""
        p = _ray_on_plane(obs.px, obs.py, intrinsics, self.R[:, 2], self.t_mm)
        if p is None:
            return NAN, NAN, NAN
        d = p - self.p_mm
        dz = -float(self.R[:, 2] @ (obs.t_mm - self.t_mm))  # out of plane, from the poses (towards camera > 0)
        return float(self.R[:, 0] @ d) + 0.0, float(-self.R[:, 1] @ d) + 0.0, dz + 0.0


def _ray_on_plane(
    px: float, py: float, intr: CameraIntrinsics, normal: np.ndarray, point: np.ndarray
) -> np.ndarray | None:
    """Where the camera ray through pixel (px, py) meets the plane (normal, point), camera mm."""
    ray = np.array([(px - intr.cx) / intr.fx, (py - intr.cy) / intr.fy, 1.0])
    denom = float(normal @ ray)
    if abs(denom) < 1e-9:
        return None
    return ray * (float(normal @ point) / denom)


@dataclass(frozen=True)
class TrackPoint:
    """The tracked tag in one frame. Missing values are NaN (never 0): not seen, or no rest yet."""

    t_s: float
    index: int
    tag_id: int | None
    detected: bool
    px: float = NAN
    py: float = NAN
    dx_mm: float = NAN
    dy_mm: float = NAN
    dz_mm: float = NAN

    @property
    def d_mm(self) -> float:
        return math.hypot(self.dx_mm, self.dy_mm)

    def to_json(self) -> dict:
        def v(x: float, nd: int) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), nd)

        return {
            "t_s": round(self.t_s, 6),
            "index": self.index,
            "tag_id": self.tag_id,
            "detected": self.detected,
            "dx_mm": v(self.dx_mm, 4),
            "dy_mm": v(self.dy_mm, 4),
            "dz_mm": v(self.dz_mm, 4),
            "px": v(self.px, 3),
            "py": v(self.py, 3),
        }


class RestTracker:
    """Follows one tag through observations and gives its displacement from the rest pose.

    ``tag_id=None`` locks onto the first tag seen (the lowest id in that frame). The first detection
    becomes the rest pose when ``auto_rest``; ``set_rest(at_t_s)`` makes the first detection at or
    after ``at_t_s`` (None: the next detection) the new rest, e.g. at the start of each cycle."""

    def __init__(
        self, intrinsics: CameraIntrinsics | None = None, tag_id: int | None = None, auto_rest: bool = True
    ) -> None:
        self.intrinsics = intrinsics
        self.tag_id = tag_id
        self.rest: RestPose | None = None
        self._rest_at: float | None = -math.inf if auto_rest else None
        self.frames = 0
        self.detected = 0

    def set_rest(self, at_t_s: float | None = None) -> None:
        self._rest_at = -math.inf if at_t_s is None else float(at_t_s)

    @property
    def rest_pending(self) -> bool:
        return self._rest_at is not None

    def update(
        self, t_s: float, index: int, observations: list[TagObservation], intrinsics: CameraIntrinsics | None = None
    ) -> TrackPoint:
        intr = intrinsics or self.intrinsics
        if intr is None:
            raise CalibrationError("no camera intrinsics for tracking: pass a calibration or default intrinsics")
        self.frames += 1
        if self.tag_id is None and observations:
            self.tag_id = min(o.tag_id for o in observations)
        obs = next((o for o in observations if o.tag_id == self.tag_id), None)
        if obs is None:
            return TrackPoint(t_s, index, self.tag_id, False)
        self.detected += 1
        if self._rest_at is not None and t_s >= self._rest_at:
            self.rest = RestPose.from_observation(obs, t_s, intr)
            self._rest_at = None
        if self.rest is None:
            return TrackPoint(t_s, index, self.tag_id, True, obs.px, obs.py)
        dx, dy, dz = self.rest.displacement(obs, intr)
        return TrackPoint(t_s, index, self.tag_id, True, obs.px, obs.py, dx, dy, dz)


class Tracker:
    """Detection and displacement in the calling process (offline tracking, tests, benchmarks)."""

    def __init__(
        self,
        tag_size_mm: float,
        intrinsics: CameraIntrinsics | None = None,
        *,
        tag_id: int | None = None,
        quad_decimate: float = 2.0,
        auto_rest: bool = True,
    ) -> None:
        if not tag_size_mm > 0:
            raise ValueError("tag size must be positive (mm)")
        self.tag_size_mm = float(tag_size_mm)
        self.intrinsics = intrinsics
        self.detector = TagDetector(quad_decimate=quad_decimate)
        self.rest = RestTracker(intrinsics, tag_id, auto_rest)

    def intrinsics_for(self, image: np.ndarray) -> CameraIntrinsics:
        h, w = image.shape[:2]
        if self.intrinsics is None:
            self.intrinsics = CameraIntrinsics.default_for(w, h)
        return self.intrinsics.for_size(w, h)

    def process(self, frame: Frame) -> TrackPoint:
        intr = self.intrinsics_for(frame.image)
        obs = self.detector.detect(frame.image, intr, self.tag_size_mm)
        return self.rest.update(frame.t_s, frame.index, obs, intr)

    def set_rest(self, at_t_s: float | None = None) -> None:
        self.rest.set_rest(at_t_s)

    def close(self) -> None:
        self.detector.close()

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
