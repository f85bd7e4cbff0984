"""``smatui camera-calib IMAGE|VIDEO... --board COLSxROWS --square-mm S --out FILE [--json]``."""

from __future__ import annotations

import json

from .common import EXIT_OK, add_param, usage_errors


def add_parser(sub) -> None:
    p = sub.add_parser(
        "camera-calib",
        help="calibrate the camera from checkerboard photos or a video",
        description="Calibrate the tracking camera from 5 or more views of a printed checkerboard "
        "(whole board visible, tilted in several directions).",
    )
    p.add_argument("inputs", nargs="+", metavar="IMAGE|VIDEO", help="photos (.png, .jpg) or video files")
    p.add_argument(
        "--board",
        required=True,
        metavar="COLSxROWS",
        help="inner corners of the checkerboard, e.g. 9x6 for a board of 10x7 squares",
    )
    add_param(p, "--square-mm", "square_mm", required=True, metavar="S")
    p.add_argument("--out", required=True, metavar="FILE", help="where to save the calibration (JSON)")
    add_param(p, "--every", "every", metavar="N")
    p.add_argument("--json", action="store_true", help="print the saved calibration as JSON")
    p.set_defaults(handler=cmd_camera_calib)


def cmd_camera_calib(args) -> int:
    from ..core.errors import SmatuiError
    from ..vision.board_calib import calibrate_files

    with usage_errors(ValueError, SmatuiError, OSError):
        intr = calibrate_files(args.inputs, args.board, args.square_mm, args.out, args.every)
    if args.json:
        print(json.dumps(intr.to_dict()))
    else:
        print(
            f"saved {args.out}: fx {intr.fx:.1f} px, fy {intr.fy:.1f} px, centre ({intr.cx:.1f}, {intr.cy:.1f}) px, "
            f"{intr.width}x{intr.height}, reprojection error {intr.rms_px:.3f} px from {intr.n_views} views"
        )
    return EXIT_OK
