"""``smatui track VIDEO --tag-size-mm S [--camera-calib FILE] [--tag-id N] [--json]``: offline tracking.

Prints per frame the time, tag id, tip displacement in mm from the first detection (the rest pose)
and the pixel position; frames without the tag show ``-`` (``null`` in JSON), never 0.
Exit codes: 0 done, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ..core.limits import check
from .calibration import CalibrationError, CameraIntrinsics, load_calibration
from .cameras import CameraError, VideoSource
from .tracker import Tracker, TrackPoint


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "track", help="track an AprilTag (tag36h11) in a video and print the tip displacement in mm",
        description="Track a tag36h11 AprilTag through a video file. Displacement is in mm from the first "
                    "frame where the tag is seen, along the tag's own axes (dy towards the tag's top).")
    p.add_argument("video", metavar="VIDEO", help="video file (.avi, .mp4)")
    p.add_argument("--tag-size-mm", type=float, required=True, metavar="S",
                   help="edge of the tag's black square in mm")
    p.add_argument("--camera-calib", metavar="FILE",
                   help="camera calibration JSON (without it default intrinsics are used, with a warning)")
    p.add_argument("--tag-id", type=int, metavar="N", help="track this tag id (default: the first tag seen)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--quad-decimate", type=float, default=2.0, metavar="F",
                   help="detector decimation: 1.0 is slower and finds smaller tags (default 2.0)")
    p.set_defaults(func=run, handler=run)
    return p


def _fmt(x: float, nd: int) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{nd}f}"


def run(args: argparse.Namespace) -> int:
    try:
        if not (args.tag_size_mm > 0 and math.isfinite(args.tag_size_mm)):
            raise ValueError(f"--tag-size-mm must be a positive size in mm, not {args.tag_size_mm:g}")
        check("tag_size_mm", args.tag_size_mm, "--tag-size-mm")
        if args.tag_id is not None and args.tag_id < 0:
            raise ValueError(f"--tag-id must be 0 or more, not {args.tag_id}")
        if args.tag_id is not None:
            check("tag_id", args.tag_id, "--tag-id")
        # The detector's C code segfaulted on --quad-decimate 400 and accepted nan: checked before it starts.
        check("quad_decimate", args.quad_decimate, "--quad-decimate")
        intr = load_calibration(args.camera_calib) if args.camera_calib else None
        source = VideoSource(str(args.video), gray=True)
    except (ValueError, CalibrationError, CameraError) as exc:
        print(f"smatui track: {exc}", file=sys.stderr)
        return 2
    warnings: list[str] = []
    points: list[TrackPoint] = []
    try:
        if intr is None:
            intr = CameraIntrinsics.default_for(source.width, source.height)
            warnings.append(intr.warning)
            print(f"smatui track: warning: {intr.warning}", file=sys.stderr)
        intr = intr.for_size(source.width, source.height)
        with Tracker(args.tag_size_mm, intr, tag_id=args.tag_id, quad_decimate=args.quad_decimate) as tracker:
            while (frame := source.read()) is not None:
                points.append(tracker.process(frame))
    except (CalibrationError, CameraError) as exc:
        print(f"smatui track: {exc}", file=sys.stderr)
        return 2
    finally:
        source.close()
    if not points:
        print(f"smatui track: video {args.video} has no frames: check the file", file=sys.stderr)
        return 2
    seen = sum(p.detected for p in points)
    tag_id = points[-1].tag_id
    if seen == 0:
        warnings.append("no tag36h11 tag" + (f" with id {args.tag_id}" if args.tag_id is not None else "")
                        + " was found in any frame: check --tag-id, focus and lighting")
        print(f"smatui track: warning: {warnings[-1]}", file=sys.stderr)
    # Frames before the tag id was known carry no id; give them the id that was tracked.
    frames = [{**p.to_json(), "tag_id": tag_id} for p in points]
    if args.json:
        out = {"video": str(args.video), "tag_size_mm": args.tag_size_mm, "tag_id": tag_id,
               "fps": source.fps, "intrinsics": intr.to_dict(), "warnings": warnings,
               "n_frames": len(points), "n_detected": seen, "frames": frames}
        json.dump(out, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    print(f"{'t_s':>9} {'tag':>4} {'dx_mm':>8} {'dy_mm':>8} {'px':>9} {'py':>9}")
    for p in points:
        tag = "-" if tag_id is None else str(tag_id)
        print(f"{p.t_s:9.3f} {tag:>4} {_fmt(p.dx_mm, 3):>8} {_fmt(p.dy_mm, 3):>8} "
              f"{_fmt(p.px, 2):>9} {_fmt(p.py, 2):>9}")
    print(f"{len(points)} frames, tag {'-' if tag_id is None else tag_id} seen in {seen}, "
          f"missing in {len(points) - seen}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m smatui.vision.track_cli``), same arguments as ``smatui track``."""
    parser = argparse.ArgumentParser(prog="smatui")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["track", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
