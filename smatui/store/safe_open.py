"""Open session files without hanging on damaged ones.

h5py's SWMR open of a truncated file never returns (and ignores Ctrl+C), so every reader first checks the
HDF5 superblock: a file shorter than the end-of-file address its superblock records was cut short (copied
half-way, disk full, partial download). Files being written, or left by a killed SWMR writer, are never
shorter than that address (checked against a live writer), so the check does not reject them.
"""

from __future__ import annotations

import os
import struct
from contextlib import contextmanager
from pathlib import Path

import h5py

from ..core.errors import SmatuiError

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_UNDEFINED = 0xFFFFFFFFFFFFFFFF


class DamagedFileError(SmatuiError, OSError):
    """A file that is not a whole HDF5 file; ``str()`` names the file and the reason. Still an OSError, as the
    failed open it stands for would be."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path} is damaged: {reason}")


def _superblock_eof(head: bytes, at: int) -> int | None:
    """End-of-file address recorded in the superblock at offset ``at`` of ``head`` (None: unknown layout)."""
    version = head[at + 8]
    if version >= 2:  # v2/v3: sizes at 9-10, then base, extension, EOF addresses
        size_of_offsets = head[at + 9]
        first = at + 12
        fields = 2
    else:  # v0/v1: sizes at 13-14, then 4 bytes of flags (+4 for v1), base, free-space, EOF addresses
        size_of_offsets = head[at + 13]
        first = at + 24 + (4 if version == 1 else 0)
        fields = 2
    fmt = {2: "<H", 4: "<I", 8: "<Q"}.get(size_of_offsets)
    if fmt is None:
        return None
    eof_at = first + fields * size_of_offsets
    if eof_at + size_of_offsets > len(head):
        return None
    # Compared with the file size as it is: with a user block HDF5 stores it including the block (checked).
    eof = struct.unpack_from(fmt, head, eof_at)[0]
    return None if eof == _UNDEFINED else eof


def check_intact(path: str | os.PathLike) -> None:
    """Raise DamagedFileError unless ``path`` is a whole HDF5 file (signature present, nothing cut off)."""
    path = Path(path)
    size = path.stat().st_size
    with path.open("rb") as fh:
        # The superblock sits at 0, 512, 1024, 2048, ... (a user block may come first).
        at = 0
        while True:
            fh.seek(at)
            head = fh.read(96)
            if head[:8] == HDF5_SIGNATURE:
                break
            at = 512 if at == 0 else at * 2
            if at >= size or at > 1 << 20:
                if size < 96:
                    raise DamagedFileError(path, f"only {size} bytes, too short for an HDF5 file (cut short?)")
                raise DamagedFileError(path, "no HDF5 signature: not an HDF5 file")
    if len(head) < 48:
        raise DamagedFileError(path, f"only {size} bytes, cut off inside the HDF5 header")
    eof = _superblock_eof(head, 0)
    if eof is None:
        return  # a layout we do not know: leave the judgement to HDF5
    if size < eof:
        raise DamagedFileError(
            path, f"truncated: {size} of {eof} bytes present (copied half-way or written to a full disk); copy it again"
        )


@contextmanager
def open_swmr(path: str | os.PathLike):
    """``h5py.File(path, 'r', swmr=True)`` after the damage check (raises DamagedFileError or OSError)."""
    check_intact(path)
    with h5py.File(path, "r", swmr=True) as f:
        yield f
