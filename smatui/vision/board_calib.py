"""Camera calibration from files (``smatui camera-calib``): checkerboard photos, or frames of a video,
calibrated with OpenCV and saved as JSON for ``smatui track --camera-calib`` and the lift protocol.

Bad input raises ``ValueError``, ``CalibrationError`` or ``CameraError`` with a one-line message.
"""

from __future__ import annotations

from pathlib import Path

from ..core.limits import check
from .calibration import CameraIntrinsics, calibrate, save_calibration
from .cameras import CameraError, VideoSource

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6) inner corners."""
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--board takes inner corners as COLSxROWS (e.g. 9x6), not '{text}'") from None
    if cols < 2 or rows < 2:
        raise ValueError(f"--board needs at least 2x2 inner corners, not '{text}'")
    for n in (cols, rows):  # 99999x99999 asked OpenCV for a board of 10^10 corners (MemoryError)
        check("board_corners", n, f"--board {text}:")
    return cols, rows


def board_images(paths: list[str], every: int):
    """Grey images of the photos, and of every ``every``-th frame of the videos."""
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


def calibrate_files(
    inputs: list[str], board: str, square_mm: float, out: str | Path, every: int = 10
) -> CameraIntrinsics:
    """Calibrate from the inputs and save the intrinsics to ``out``; returns them."""
    corners = parse_board(board)
    if not square_mm > 0:
        raise ValueError(f"--square-mm must be a positive size in mm, not {square_mm:g}")
    check("square_mm", square_mm, "--square-mm")
    if every < 1:
        raise ValueError(f"--every must be 1 or more, not {every}")
    check("every", every, "--every")
    out = Path(out)
    if not out.parent.is_dir():
        raise ValueError(f"folder {out.parent} for --out does not exist: create it or pick another path")
    intr = calibrate(list(board_images(inputs, every)), corners, square_mm)
    save_calibration(intr, out)
    return intr
