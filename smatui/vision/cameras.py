"""Camera sources behind one small interface: ``read() -> Frame | None`` (None: the stream ended).

* ``VideoSource``: a real camera (device index) or a video file, through ``cv2.VideoCapture``.
* ``SyntheticCamera``: renders the limb with a tag36h11 tag at its tip, seen by a pinhole camera
  at a realistic distance, with perspective, blur and noise (seeded), so the tracker meets what a
  real camera gives. The tip position comes from a motion callable ``motion(t_s)`` or is set per
  frame by the simulation (``set_tip`` / ``render``).
* ``write_video`` / ``record_synthetic_video``: short video files with known motion (MJPG in .avi).

Geometry of the synthetic scene: the limb lies in a plane; plane coordinates in mm have x to the
right and y up (the lift direction). The camera looks at that plane from ``distance_mm`` with a
small tilt. The tag is printed upright (its top towards +y), so the tracker's dy is the lift.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ..core.errors import SmatuiError
from .calibration import CameraIntrinsics


class CameraError(SmatuiError):
    """A camera or video could not be opened or stopped delivering; the message says what to do."""


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # uint8, gray (H, W) or BGR (H, W, 3)
    t_s: float  # seconds, on the source's time base (video: position in file)
    index: int  # 0, 1, 2 ... in the order read


@runtime_checkable
class CameraSource(Protocol):
    width: int
    height: int
    fps: float

    def read(self) -> Frame | None: ...

    def close(self) -> None: ...


# --------------------------------------------------------------------------------------------
# Real cameras and video files


def parse_camera_spec(spec: int | str) -> int | str:
    """'0' or 0 -> device index 0; anything else is a path to a video file."""
    if isinstance(spec, int):
        return spec
    s = str(spec).strip()
    return int(s) if s.isdigit() else s


class VideoSource:
    """A camera (device index) or a video file opened with ``cv2.VideoCapture``.

    Timestamps: for files, frame index / file fps (the position in the video); for devices, the
    ``clock`` given (an object with ``now()``) or seconds since opening.
    """

    def __init__(
        self,
        spec: int | str,
        *,
        clock=None,
        gray: bool = False,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
    ) -> None:
        import cv2

        self.spec = parse_camera_spec(spec)
        self.gray = gray
        self.is_file = isinstance(self.spec, str)
        if self.is_file and not Path(self.spec).is_file():
            raise CameraError(f"video file {self.spec} not found: check the path")
        old_level = _quiet_opencv()
        try:
            self._cap = cv2.VideoCapture(self.spec)
            opened = self._cap.isOpened()
        finally:
            _restore_opencv(old_level)
        if not opened:
            self._cap.release()
            if self.is_file:
                raise CameraError(
                    f"cannot open video file {self.spec}: OpenCV cannot read it (use an .avi or .mp4 video)"
                )
            raise CameraError(
                f"cannot open camera {self.spec}: no such device or it is in use; check the cable, "
                "close other programs using it, or pick another camera index"
            )
        if not self.is_file:
            if width:
                self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            if height:
                self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
            if fps:
                self._cap.set(cv2.CAP_PROP_FPS, fps)
        self.width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0) or 30.0
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT)) if self.is_file else None
        self._clock = clock
        self._t0 = time.perf_counter()
        self._index = 0

    def read(self) -> Frame | None:
        import cv2

        if self._cap is None:
            return None
        ok, img = self._cap.read()
        if not ok or img is None:
            if self.is_file:
                return None
            raise CameraError(f"camera {self.spec} stopped delivering frames: check the cable and restart tracking")
        if self.is_file:
            t_s = self._index / self.fps
        else:
            t_s = self._clock.now() if self._clock is not None else time.perf_counter() - self._t0
        if self.gray and img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        frame = Frame(img, float(t_s), self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _quiet_opencv():
    # OpenCV prints multi-line WARN logs when an open fails; we raise our own one-line error instead.
    import cv2

    try:
        old = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        return old
    except AttributeError:  # pragma: no cover - older OpenCV builds
        return None


def _restore_opencv(level) -> None:
    import cv2

    if level is not None:
        cv2.utils.logging.setLogLevel(level)


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float, codec: str = "MJPG") -> int:
    """Write frames (gray or BGR uint8, one size) to a video file; returns the number written.

    MJPG in .avi works with the OpenCV wheel here (FFV1 gives a lossless .avi)."""
    import cv2

    path = Path(path)
    writer = None
    n = 0
    try:
        for img in frames:
            if writer is None:
                h, w = img.shape[:2]
                writer = cv2.VideoWriter(
                    str(path), cv2.VideoWriter_fourcc(*codec), float(fps), (w, h), isColor=img.ndim == 3
                )
                if not writer.isOpened():
                    raise CameraError(
                        f"cannot write video {path} with codec {codec}: use an .avi file name with codec MJPG"
                    )
                if codec == "MJPG":
                    writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
            writer.write(img)
            n += 1
    finally:
        if writer is not None:
            writer.release()
    return n


# --------------------------------------------------------------------------------------------
# Synthetic camera


def tag36h11_image(tag_id: int, cell_px: int = 16) -> np.ndarray:
    """The canonical tag36h11 image (black border included, no white quiet zone), uint8.

    OpenCV draws the AprilTag families rotated 180 degrees from the canonical images, so turn it
    back: then corner order and yaw match the AprilTag library."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    if not 0 <= tag_id < d.bytesList.shape[0]:
        raise ValueError(f"tag36h11 has ids 0..{d.bytesList.shape[0] - 1}, not {tag_id}")
    cells = np.rot90(cv2.aruco.generateImageMarker(d, tag_id, 8), 2)
    return np.kron(cells, np.ones((cell_px, cell_px), np.uint8))


def rotation_xyz(rx_deg: float, ry_deg: float, rz_deg: float = 0.0) -> np.ndarray:
    rx, ry, rz = (math.radians(a) for a in (rx_deg, ry_deg, rz_deg))
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rx @ Ry @ Rz


@dataclass(frozen=True)
class PlaneView:
    """A pinhole camera looking at a plane. ``H`` maps plane mm (x right, y up) to pixels."""

    intrinsics: CameraIntrinsics
    distance_mm: float = 400.0
    tilt_x_deg: float = 8.0
    tilt_y_deg: float = -5.0

    @property
    def plane_axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x axis, y axis, origin) of the plane in camera coordinates (mm)."""
        R = rotation_xyz(self.tilt_x_deg, self.tilt_y_deg)
        ex = R @ np.array([1.0, 0.0, 0.0])
        ey = R @ np.array([0.0, -1.0, 0.0])  # plane "up" is image "up" (camera y points down)
        origin = np.array([0.0, 0.0, self.distance_mm])
        return ex, ey, origin

    @property
    def H(self) -> np.ndarray:
        ex, ey, origin = self.plane_axes
        return self.intrinsics.matrix @ np.column_stack([ex, ey, origin])

    def project(self, pts_mm: np.ndarray) -> np.ndarray:
        """Plane points (N, 2) in mm to pixel positions (N, 2), OpenCV convention."""
        pts = np.column_stack([np.asarray(pts_mm, float), np.ones(len(pts_mm))]) @ self.H.T
        return pts[:, :2] / pts[:, 2:3]


def _texture_to_plane(tex_w: int, tex_h: int, width_mm: float, height_mm: float) -> np.ndarray:
    """Texture pixel centres -> plane mm, texture centred on the origin, its top row towards +y."""
    sx, sy = width_mm / tex_w, height_mm / tex_h
    return np.array([[sx, 0.0, -width_mm / 2 + 0.5 * sx], [0.0, -sy, height_mm / 2 - 0.5 * sy], [0, 0, 1]])


def _placement(x_mm: float, y_mm: float, rot_deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(rot_deg)), math.sin(math.radians(rot_deg))
    return np.array([[c, -s, x_mm], [s, c, y_mm], [0.0, 0.0, 1.0]])


def warp_patch(canvas: np.ndarray, texture: np.ndarray, H_tex_to_img: np.ndarray, supersample: int = 4) -> None:
    """Paint ``texture`` (float32, gray) into ``canvas`` (float32) through a homography, anti-aliased.

    Only the patch's bounding box is rendered, ``supersample`` times finer, then area-averaged: that
    gives edges with the partial-pixel coverage a real sensor records."""
    import cv2

    th, tw = texture.shape
    corners = np.array([[-0.5, -0.5, 1], [tw - 0.5, -0.5, 1], [tw - 0.5, th - 0.5, 1], [-0.5, th - 0.5, 1]]).T
    p = H_tex_to_img @ corners
    if np.any(p[2] <= 0):
        return
    p = p[:2] / p[2]
    h, w = canvas.shape
    x0, y0 = max(int(math.floor(p[0].min())) - 2, 0), max(int(math.floor(p[1].min())) - 2, 0)
    x1, y1 = min(int(math.ceil(p[0].max())) + 3, w), min(int(math.ceil(p[1].max())) + 3, h)
    if x1 <= x0 or y1 <= y0:
        return
    s = supersample
    # ROI pixel u (centre convention) -> supersampled coordinate s*(u + 0.5) - 0.5
    S = np.array([[s, 0, s * (0.5 - x0) - 0.5], [0, s, s * (0.5 - y0) - 0.5], [0, 0, 1.0]])
    Hs = S @ H_tex_to_img
    size = ((x1 - x0) * s, (y1 - y0) * s)
    patch = cv2.warpPerspective(texture, Hs, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    mask = cv2.warpPerspective(np.ones_like(texture), Hs, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    roi = (x1 - x0, y1 - y0)
    patch = cv2.resize(patch, roi, interpolation=cv2.INTER_AREA)
    mask = cv2.resize(mask, roi, interpolation=cv2.INTER_AREA)
    region = canvas[y0:y1, x0:x1]
    region *= 1.0 - mask
    region += patch  # patch is already weighted by coverage (texture * mask)


@dataclass(frozen=True)
class SceneConfig:
    """Everything that shapes a synthetic frame (picklable, so a tracker process can build the camera)."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0  # exact for the synthetic camera: its intrinsics are known
    distance_mm: float = 400.0
    tilt_x_deg: float = 8.0
    tilt_y_deg: float = -5.0
    tag_id: int = 0
    tag_size_mm: float = 25.0  # edge of the black square, as AprilTag defines tag size
    rest_tip_mm: tuple[float, float] = (20.0, -20.0)  # tag centre at rest, plane mm
    base_mm: tuple[float, float] = (-260.0, -20.0)  # where the limb is clamped (outside the view)
    limb_width_mm: float = 18.0
    fps: float = 30.0
    blur_sigma_px: float = 0.7  # optics and focus
    noise_sigma: float = 2.5  # sensor noise, gray levels
    brightness: float = 1.0  # scales the whole scene (lighting)
    seed: int = 0
    supersample: int = 4

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fov(self.width, self.height, self.hfov_deg)

    @property
    def view(self) -> PlaneView:
        return PlaneView(self.intrinsics, self.distance_mm, self.tilt_x_deg, self.tilt_y_deg)


TipState = tuple  # (dx_mm, dy_mm) or (dx_mm, dy_mm, rot_deg); None = tag hidden
Motion = Callable[[float], "TipState | None"]


@dataclass
class SyntheticCamera:
    """Renders the limb with its tag at a commanded tip displacement from rest (mm, plane x right, y up).

    ``read()`` gives frame k at ``t_s = k / fps`` with the tip from ``motion(t_s)`` if a motion is
    given, else from the last ``set_tip``. ``render(dx, dy)`` renders one frame directly. A tip of
    None, or ``occluded=True``, hides the tag (something in front of it), for missed detections.
    Frames are gray uint8 and deterministic for a given seed and frame index.
    """

    config: SceneConfig = field(default_factory=SceneConfig)
    motion: Motion | None = None

    def __post_init__(self) -> None:
        import cv2

        c = self.config
        self.width, self.height, self.fps = c.width, c.height, c.fps
        self.intrinsics = c.intrinsics
        self.view = c.view
        self._H = self.view.H
        self._index = 0
        self._tip: TipState | None = (0.0, 0.0)
        self.last_truth: TipState | None = None
        rng = np.random.default_rng(c.seed)
        # Background: a smooth, uneven bench surface with some blotches (fixed camera: rendered once).
        yy, xx = np.mgrid[0 : c.height, 0 : c.width].astype(np.float32)
        bg = 150 + 30 * (xx / c.width) - 20 * (yy / c.height)
        blot = rng.normal(0, 1, (c.height // 16 + 1, c.width // 16 + 1)).astype(np.float32)
        bg += 12 * cv2.resize(blot, (c.width, c.height), interpolation=cv2.INTER_CUBIC)
        self._background = bg.astype(np.float32)
        # The label on the tip: white card with the tag and one cell of quiet zone plus margin.
        cell_px = 12
        tag = tag36h11_image(c.tag_id, cell_px).astype(np.float32)
        pad = int(1.5 * cell_px)
        card = np.pad(tag * 0.85 + 25, pad, constant_values=235.0)  # print: black ~25, white ~235
        self._card = card.astype(np.float32)
        self._card_mm = c.tag_size_mm * card.shape[0] / tag.shape[0]
        self._card_A = _texture_to_plane(card.shape[1], card.shape[0], self._card_mm, self._card_mm)
        # Something dark held in front of the tag (a hand, the mass swinging): for occlusion.
        cover = np.full((8, 8), 60.0, np.float32)
        self._cover = cover
        self._cover_A = _texture_to_plane(8, 8, self._card_mm * 1.1, self._card_mm * 1.1)
        # Noise bank: per frame a seeded random view into it (cheap, deterministic per index).
        self._noise_pad = 32
        self._noise = [
            rng.standard_normal((c.height + self._noise_pad, c.width + self._noise_pad), dtype=np.float32)
            * c.noise_sigma
            for _ in range(2)
        ]

    # -- the CameraSource interface
    def read(self) -> Frame:
        t_s = self._index / self.fps
        tip = self.motion(t_s) if self.motion is not None else self._tip
        frame = self.render_tip(tip, t_s=t_s, index=self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        pass

    # -- control from a simulation
    def set_tip(self, dx_mm: float | None, dy_mm: float | None = None, rot_deg: float = 0.0) -> None:
        """Hold the tip here (displacement from rest, mm) for the next ``read()``; None hides the tag."""
        self._tip = None if dx_mm is None else (float(dx_mm), float(dy_mm or 0.0), float(rot_deg))

    def render(
        self,
        dx_mm: float,
        dy_mm: float,
        *,
        rot_deg: float = 0.0,
        occluded: bool = False,
        t_s: float = 0.0,
        index: int = 0,
    ) -> Frame:
        return self.render_tip((dx_mm, dy_mm, rot_deg), t_s=t_s, index=index, occluded=occluded)

    def render_blank(self, *, t_s: float = 0.0, index: int = 0) -> Frame:
        """The scene with the tag hidden."""
        return self.render_tip(None, t_s=t_s, index=index)

    def tag_center_px(self, dx_mm: float, dy_mm: float) -> tuple[float, float]:
        """Where the tag centre appears (OpenCV pixel convention): ground truth for tests."""
        x0, y0 = self.config.rest_tip_mm
        u, v = self.view.project(np.array([[x0 + dx_mm, y0 + dy_mm]]))[0]
        return float(u), float(v)

    def render_tip(self, tip: TipState | None, *, t_s: float, index: int, occluded: bool = False) -> Frame:
        import cv2

        c = self.config
        img = self._background.copy()
        x0, y0 = c.rest_tip_mm
        if tip is None:
            dx, dy, rot = 0.0, 0.0, 0.0
            occluded = True
        else:
            dx, dy = float(tip[0]), float(tip[1])
            rot = float(tip[2]) if len(tip) > 2 else 0.0
        tx, ty = x0 + dx, y0 + dy
        # The limb: a band from the clamp to the tip, then the mass hanging below the tip.
        bx, by = c.base_mm
        ang = math.atan2(ty - by, tx - bx)
        nx, ny = -math.sin(ang) * c.limb_width_mm / 2, math.cos(ang) * c.limb_width_mm / 2
        band = np.array([[bx + nx, by + ny], [tx + nx, ty + ny], [tx - nx, ty - ny], [bx - nx, by - ny]])
        mass = np.array(
            [
                [tx - 8, ty - self._card_mm / 2 - 2],
                [tx + 8, ty - self._card_mm / 2 - 2],
                [tx + 8, ty - self._card_mm / 2 - 22],
                [tx - 8, ty - self._card_mm / 2 - 22],
            ]
        )
        for poly, gray in ((band, 95.0), (mass, 70.0)):
            px = np.round(self.view.project(poly) * 16).astype(np.int32)
            cv2.fillPoly(img, [px], gray, lineType=cv2.LINE_AA, shift=4)
        place = _placement(tx, ty, rot)
        if tip is not None:
            warp_patch(img, self._card, self._H @ place @ self._card_A, c.supersample)
        if occluded:
            warp_patch(img, self._cover, self._H @ place @ self._cover_A, 2)
        if c.brightness != 1.0:
            img *= c.brightness
        if c.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), c.blur_sigma_px)
        if c.noise_sigma > 0:
            rng = np.random.default_rng((c.seed, index))
            k = int(rng.integers(len(self._noise)))
            oy, ox = (int(v) for v in rng.integers(0, self._noise_pad, 2))
            img += self._noise[k][oy : oy + c.height, ox : ox + c.width]
        out = np.clip(img, 0, 255).astype(np.uint8)
        self.last_truth = None if tip is None or occluded else (dx, dy, rot)
        return Frame(out, float(t_s), int(index))


def record_synthetic_video(
    path: str | Path, camera: SyntheticCamera, n_frames: int, codec: str = "MJPG"
) -> list[TipState | None]:
    """Write ``n_frames`` from ``camera.read()`` to a video; returns the true tip per frame (None: hidden)."""
    truth: list[TipState | None] = []

    def frames():
        for _ in range(n_frames):
            f = camera.read()
            truth.append(camera.last_truth)
            yield f.image

    write_video(path, frames(), camera.fps, codec)
    return truth


@dataclass(frozen=True)
class SineLift:
    """A picklable tip motion: lift cycles ``dy = amp * (1 - cos)/2``, hidden during ``gaps``.

    ``gaps`` are (start_s, end_s) windows where the tag is hidden (returns None)."""

    amplitude_mm: float = 20.0
    period_s: float = 2.0
    dx_per_dy: float = 0.15  # the tip swings a little sideways as it lifts
    gaps: Sequence[tuple[float, float]] = ()

    def __call__(self, t_s: float) -> TipState | None:
        if any(a <= t_s < b for a, b in self.gaps):
            return None
        dy = self.amplitude_mm * 0.5 * (1 - math.cos(2 * math.pi * t_s / self.period_s))
        return (self.dx_per_dy * dy, dy, 0.0)
