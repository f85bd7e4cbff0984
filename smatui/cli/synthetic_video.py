"""``python -m smatui.cli.synthetic_video OUT.avi [--frames N]``: a demo video of lift cycles with known motion."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .common import EXIT_OK, EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    from ..vision.cameras import CameraError, SceneConfig, SineLift, SyntheticCamera, record_synthetic_video

    ap = argparse.ArgumentParser(prog="python -m smatui.cli.synthetic_video", description=__doc__)
    ap.add_argument("out", help="video file to write (.avi)")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--amplitude-mm", type=float, default=20.0)
    ap.add_argument("--period-s", type=float, default=2.0)
    ap.add_argument("--truth", help="also write the true tip per frame to this JSON file")
    args = ap.parse_args(argv)
    cam = SyntheticCamera(SceneConfig(), SineLift(args.amplitude_mm, args.period_s))
    try:
        truth = record_synthetic_video(args.out, cam, args.frames)
    except CameraError as exc:
        print(f"smatui: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.truth:
        Path(args.truth).write_text(
            json.dumps({"fps": cam.fps, "tag_size_mm": cam.config.tag_size_mm, "tip_mm": truth}) + "\n"
        )
    print(
        f"wrote {args.out}: {args.frames} frames at {cam.fps:g} fps, tag36h11 id {cam.config.tag_id}, "
        f"{cam.config.tag_size_mm:g} mm tag at {cam.config.distance_mm:g} mm"
    )
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
