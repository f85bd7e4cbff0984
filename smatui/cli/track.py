"""``smatui track VIDEO --tag-size-mm S [--camera-calib FILE] [--tag-id N] [--json]``: offline tracking.

Prints per frame the time, tag id, tip displacement in mm from the first detection (the rest pose)
and the pixel position; frames without the tag show ``-`` (``null`` in JSON), never 0.
"""

from __future__ import annotations

import json
import math
import sys

from .common import EXIT_OK, add_param, usage_errors, warn


def add_parser(sub) -> None:
    p = sub.add_parser(
        "track",
        help="track an AprilTag (tag36h11) in a video and print the tip displacement in mm",
        description="Track a tag36h11 AprilTag through a video file. Displacement is in mm from the first "
        "frame where the tag is seen, along the tag's own axes (dy towards the tag's top).",
    )
    p.add_argument("video", metavar="VIDEO", help="video file (.avi, .mp4)")
    add_param(p, "--tag-size-mm", "tag_size_mm", required=True, metavar="S")
    p.add_argument(
        "--camera-calib",
        metavar="FILE",
        help="camera calibration JSON (without it default intrinsics are used, with a warning)",
    )
    add_param(p, "--tag-id", "tag_id", default_text="the first tag seen", metavar="N")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_param(p, "--quad-decimate", "quad_decimate", metavar="F")
    p.set_defaults(handler=cmd_track)


def _fmt(x: float, nd: int) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{nd}f}"


def cmd_track(args) -> int:
    from ..core.errors import SmatuiError
    from ..vision.video_track import track_video

    with usage_errors(ValueError, SmatuiError):
        run = track_video(
            args.video,
            args.tag_size_mm,
            camera_calib=args.camera_calib,
            tag_id=args.tag_id,
            quad_decimate=args.quad_decimate,
        )
    for w in run.warnings:
        warn(w)
    if args.json:
        json.dump(run.to_json(), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return EXIT_OK
    tag = "-" if run.tag_id is None else str(run.tag_id)
    print(f"{'t_s':>9} {'tag':>4} {'dx_mm':>8} {'dy_mm':>8} {'px':>9} {'py':>9}")
    for p in run.points:
        print(
            f"{p.t_s:9.3f} {tag:>4} {_fmt(p.dx_mm, 3):>8} {_fmt(p.dy_mm, 3):>8} {_fmt(p.px, 2):>9} {_fmt(p.py, 2):>9}"
        )
    print(
        f"{len(run.points)} frames, tag {tag} seen in {run.n_detected}, missing in {len(run.points) - run.n_detected}"
    )
    return EXIT_OK
