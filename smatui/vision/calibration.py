"""Camera intrinsics: checkerboard calibration with OpenCV, saved as JSON and reused.

Pixel convention everywhere in smatui.vision is OpenCV's: the centre of pixel 0 is at 0.0.
(pupil-apriltags reports positions +0.5 px from that; the tracker converts at its boundary.)

Without a calibration file the tracker may run on ``CameraIntrinsics.default_for(w, h)``:
those guess the focal length from a typical 60-degree webcam, so distances in mm can be off
by 10 % or more. Such intrinsics carry ``is_default = True`` and a ``warning`` the UI shows.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import CalibrationError

#: Horizontal field of view assumed when no calibration exists (a typical USB webcam).
DEFAULT_HFOV_DEG = 60.0
FORMAT = "smatui-camera-calibration"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (pixels, OpenCV convention) plus OpenCV distortion coefficients."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, ...] = ()
    is_default: bool = False
    rms_px: float | None = None
    n_views: int | None = None
    source: str = ""

    @classmethod
    def default_for(cls, width: int, height: int, hfov_deg: float = DEFAULT_HFOV_DEG) -> CameraIntrinsics:
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(
            fx=f,
            fy=f,
            cx=(width - 1) / 2.0,
            cy=(height - 1) / 2.0,
            width=int(width),
            height=int(height),
            is_default=True,
            source=f"default ({hfov_deg:g} deg field of view)",
        )

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> CameraIntrinsics:
        """Exact intrinsics of an ideal camera (used by the synthetic camera, not a guess)."""
        d = cls.default_for(width, height, hfov_deg)
        return cls(
            fx=d.fx,
            fy=d.fy,
            cx=d.cx,
            cy=d.cy,
            width=d.width,
            height=d.height,
            source=f"ideal pinhole, {hfov_deg:g} deg field of view",
        )

    @property
    def warning(self) -> str | None:
        if not self.is_default:
            return None
        return (
            f"camera not calibrated: using default intrinsics (fx={self.fx:.0f} px from a "
            f"{DEFAULT_HFOV_DEG:g} deg field of view), so mm can be off by 10 % or more; "
            "calibrate with a checkerboard and pass the file"
        )

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_array(self) -> np.ndarray:
        return np.array(self.dist if self.dist else (0.0, 0.0, 0.0, 0.0, 0.0), dtype=float)

    @property
    def has_distortion(self) -> bool:
        return any(abs(c) > 1e-9 for c in self.dist)

    def for_size(self, width: int, height: int) -> CameraIntrinsics:
        """These intrinsics for frames of another size of the same camera (scaled), or an error."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.01 * max(sx, sy):
            raise CalibrationError(
                f"calibration was made at {self.width}x{self.height} but frames are {width}x{height} "
                "(another aspect ratio): calibrate at this resolution"
            )
        # Scale in pixel-edge coordinates, then return to OpenCV's centre convention.
        return CameraIntrinsics(
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            width=int(width),
            height=int(height),
            dist=self.dist,
            is_default=self.is_default,
            rms_px=self.rms_px,
            n_views=self.n_views,
            source=self.source + f" (scaled to {width}x{height})",
        )

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "dist": list(self.dist),
            "is_default": self.is_default,
            "rms_px": self.rms_px,
            "n_views": self.n_views,
            "source": self.source,
            "pixel_convention": "opencv (centre of pixel 0 at 0.0)",
        }

    @classmethod
    def from_dict(cls, d: dict) -> CameraIntrinsics:
        try:
            return cls(
                fx=float(d["fx"]),
                fy=float(d["fy"]),
                cx=float(d["cx"]),
                cy=float(d["cy"]),
                width=int(d["width"]),
                height=int(d["height"]),
                dist=tuple(float(c) for c in d.get("dist", ())),
                is_default=bool(d.get("is_default", False)),
                rms_px=None if d.get("rms_px") is None else float(d["rms_px"]),
                n_views=None if d.get("n_views") is None else int(d["n_views"]),
                source=str(d.get("source", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(
                f"camera calibration is missing or has a bad field ({exc}): recalibrate and save it again"
            ) from None


def save_calibration(intr: CameraIntrinsics, path: str | Path) -> Path:
    path = Path(path)
    path.write_text(json.dumps(intr.to_dict(), indent=2) + "\n", encoding="utf-8")
    return path


def load_calibration(path: str | Path) -> CameraIntrinsics:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CalibrationError(f"camera calibration file {path} not found: check the path") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(
            f"camera calibration file {path} cannot be read ({exc.__class__.__name__}): "
            "pass a JSON file written by smatui"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"{path} is not a smatui camera calibration file: pass a file written by smatui")
    intr = CameraIntrinsics.from_dict(data)
    return dataclasses.replace(intr, source=str(path))


@dataclass
class BoardViews:
    """Checkerboard corners found in a set of images, ready for ``cv2.calibrateCamera``."""

    object_points: list[np.ndarray] = field(default_factory=list)
    image_points: list[np.ndarray] = field(default_factory=list)
    size: tuple[int, int] | None = None  # (width, height)
    rejected: int = 0


def find_board(images: Iterable[np.ndarray], pattern: tuple[int, int], square_mm: float) -> BoardViews:
    """Find the inner corners (``pattern`` = (columns, rows)) of a checkerboard in each image."""
    import cv2

    cols, rows = pattern
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * float(square_mm)
    views = BoardViews()
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    for img in images:
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        size = (gray.shape[1], gray.shape[0])
        if views.size is None:
            views.size = size
        elif size != views.size:
            raise CalibrationError(
                f"calibration images differ in size ({size} vs {views.size}): "
                "use images from one camera at one resolution"
            )
        found, corners = cv2.findChessboardCorners(
            gray, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not found:
            views.rejected += 1
            continue
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
        views.object_points.append(obj.copy())
        views.image_points.append(corners)
    return views


def calibrate(
    images: Sequence[np.ndarray], pattern: tuple[int, int], square_mm: float, min_views: int = 5, fix_k3: bool = True
) -> CameraIntrinsics:
    """Calibrate from checkerboard images; needs ``min_views`` images where the whole board is seen.

    ``fix_k3`` keeps the 6th-order radial term at 0: with a handful of views it only overfits."""
    import cv2

    views = find_board(images, pattern, square_mm)
    n = len(views.image_points)
    if n < min_views:
        raise CalibrationError(
            f"checkerboard {pattern[0]}x{pattern[1]} (inner corners) found in only {n} of {n + views.rejected} "
            f"images, need {min_views}: show the whole board, tilted in several directions, and check the pattern size"
        )
    w, h = views.size
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, dist, _r, _t = cv2.calibrateCamera(views.object_points, views.image_points, (w, h), None, None, flags=flags)
    dist = tuple(float(c) for c in np.ravel(dist))
    return CameraIntrinsics(
        fx=float(K[0, 0]),
        fy=float(K[1, 1]),
        cx=float(K[0, 2]),
        cy=float(K[1, 2]),
        width=w,
        height=h,
        dist=dist,
        rms_px=float(rms),
        n_views=n,
        source=f"checkerboard {pattern[0]}x{pattern[1]}, {square_mm:g} mm squares",
    )
