"""``smatui camera-calib IMAGE|VIDEO... --board COLSxROWS --square-mm S --out FILE [--json]``.

Finds a checkerboard in photos (or in frames of a video), calibrates the camera with OpenCV and
saves the intrinsics as JSON for ``smatui track --camera-calib`` and the lift protocol.
Exit codes: 0 saved, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..core.limits import check
from .calibration import CalibrationError, calibrate, save_calibration
from .cameras import CameraError, VideoSource

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "camera-calib", help="calibrate the camera from checkerboard photos or a video",
        description="Calibrate the tracking camera from 5 or more views of a printed checkerboard "
                    "(whole board visible, tilted in several directions).")
    p.add_argument("inputs", nargs="+", metavar="IMAGE|VIDEO", help="photos (.png, .jpg) or video files")
    p.add_argument("--board", required=True, metavar="COLSxROWS",
                   help="inner corners of the checkerboard, e.g. 9x6 for a board of 10x7 squares")
    p.add_argument("--square-mm", type=float, required=True, metavar="S", help="edge of one square in mm")
    p.add_argument("--out", required=True, metavar="FILE", help="where to save the calibration (JSON)")
    p.add_argument("--every", type=int, default=10, metavar="N", help="videos: use every Nth frame (default 10)")
    p.add_argument("--json", action="store_true", help="print the saved calibration as JSON")
    p.set_defaults(func=run, handler=run)
    return p


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--board takes inner corners as COLSxROWS (e.g. 9x6), not '{text}'") from None
    if cols < 2 or rows < 2:
        raise ValueError(f"--board needs at least 2x2 inner corners, not '{text}'")
    for n in (cols, rows):  # 99999x99999 asked OpenCV for a board of 10^10 corners (MemoryError)
        check("board_corners", n, f"--board {text}:")
    return cols, rows


def _images(paths: list[str], every: int):
    import cv2

    for name in paths:
        path = Path(name)
        if not path.is_file():
            raise CameraError(f"input {path} not found: check the path")
        if path.suffix.lower() in IMAGE_SUFFIXES:
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise CameraError(f"image {path} cannot be read: use a .png or .jpg photo")
            yield img
            continue
        with VideoSource(path, gray=True) as src:
            while (frame := src.read()) is not None:
                if frame.index % every == 0:
                    yield frame.image


def run(args: argparse.Namespace) -> int:
    try:
        board = _board(args.board)
        if not args.square_mm > 0:
            raise ValueError(f"--square-mm must be a positive size in mm, not {args.square_mm:g}")
        check("square_mm", args.square_mm, "--square-mm")
        if args.every < 1:
            raise ValueError(f"--every must be 1 or more, not {args.every}")
        check("every", args.every, "--every")
        out = Path(args.out)
        if not out.parent.is_dir():
            raise ValueError(f"folder {out.parent} for --out does not exist: create it or pick another path")
        intr = calibrate(list(_images(args.inputs, args.every)), board, args.square_mm)
        save_calibration(intr, out)
    except (ValueError, CalibrationError, CameraError, OSError) as exc:
        print(f"smatui camera-calib: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(intr.to_dict()))
    else:
        print(f"saved {out}: fx {intr.fx:.1f} px, fy {intr.fy:.1f} px, centre ({intr.cx:.1f}, {intr.cy:.1f}) px, "
              f"{intr.width}x{intr.height}, reprojection error {intr.rms_px:.3f} px from {intr.n_views} views")
    return 0
