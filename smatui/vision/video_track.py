"""Offline tracking of a video (``smatui track``): every frame's tip displacement in mm from the first
detection (the rest pose) and its pixel position; frames without the tag are NaN, never 0.

Bad input raises ``ValueError``, ``CalibrationError`` or ``CameraError`` with a one-line message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.limits import check
from .calibration import CameraIntrinsics, load_calibration
from .cameras import CameraError, VideoSource
from .tracker import Tracker, TrackPoint


@dataclass
class VideoTrack:
    video: str
    tag_size_mm: float
    tag_id: int | None
    fps: float
    intrinsics: CameraIntrinsics
    points: list[TrackPoint]
    warnings: list[str] = field(default_factory=list)

    @property
    def n_detected(self) -> int:
        return sum(p.detected for p in self.points)

    def to_json(self) -> dict:
        """The `smatui track --json` contract."""
        # Frames before the tag id was known carry no id; give them the id that was tracked.
        frames = [{**p.to_json(), "tag_id": self.tag_id} for p in self.points]
        return {
            "video": self.video,
            "tag_size_mm": self.tag_size_mm,
            "tag_id": self.tag_id,
            "fps": self.fps,
            "intrinsics": self.intrinsics.to_dict(),
            "warnings": self.warnings,
            "n_frames": len(self.points),
            "n_detected": self.n_detected,
            "frames": frames,
        }


def track_video(
    video: str,
    tag_size_mm: float,
    *,
    camera_calib: str | None = None,
    tag_id: int | None = None,
    quad_decimate: float = 2.0,
) -> VideoTrack:
    """Track a tag36h11 AprilTag through a video file."""
    if not (tag_size_mm > 0 and math.isfinite(tag_size_mm)):
        raise ValueError(f"--tag-size-mm must be a positive size in mm, not {tag_size_mm:g}")
    if tag_id is not None and tag_id < 0:
        raise ValueError(f"--tag-id must be 0 or more, not {tag_id}")
    check("tag_size_mm", tag_size_mm, "--tag-size-mm")
    if tag_id is not None:
        check("tag_id", tag_id, "--tag-id")
    # The detector's C code segfaulted on --quad-decimate 400 and accepted nan: checked before it starts.
    check("quad_decimate", quad_decimate, "--quad-decimate")
    intr = load_calibration(camera_calib) if camera_calib else None
    source = VideoSource(str(video), gray=True)
    warnings: list[str] = []
    points: list[TrackPoint] = []
    try:
        if intr is None:
            intr = CameraIntrinsics.default_for(source.width, source.height)
            warnings.append(intr.warning)
        intr = intr.for_size(source.width, source.height)
        with Tracker(tag_size_mm, intr, tag_id=tag_id, quad_decimate=quad_decimate) as tracker:
            while (frame := source.read()) is not None:
                points.append(tracker.process(frame))
    finally:
        source.close()
    if not points:
        raise CameraError(f"video {video} has no frames: check the file")
    run = VideoTrack(str(video), tag_size_mm, points[-1].tag_id, source.fps, intr, points, warnings)
    if run.n_detected == 0:
        warnings.append(
            "no tag36h11 tag"
            + (f" with id {tag_id}" if tag_id is not None else "")
            + " was found in any frame: check --tag-id, focus and lighting"
        )
    return run
