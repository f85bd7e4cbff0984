"""Can this folder take a run's session? Checked before anything is opened or heated.

A run into a folder that is a file, read-only, or too full would otherwise fail mid-run (or, on a full
disk, lose rows): the folder is created, a probe file is written and removed, and the free space is
compared with the run's expected size.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .session import SessionError, sample_dtype

# HDF5 overhead per session (superblock, object headers, B-trees, attributes, the cycles and events tables)
# plus room for the registry; measured files carry ~60-100 kB besides their sample rows.
SESSION_MARGIN_BYTES = 1_000_000
ROW_SAFETY = 1.25  # chunked storage: the last chunk is allocated whole


def expected_session_bytes(n_rows: int, n_channels: int) -> int:
    """Bytes a session of ``n_rows`` sample rows needs on disk, with margin."""
    return int(n_rows * sample_dtype(n_channels).itemsize * ROW_SAFETY) + SESSION_MARGIN_BYTES


def check_sessions_folder(folder: str | os.PathLike, need_bytes: int = 0) -> Path:
    """Create ``folder`` if needed and check it takes files and has ``need_bytes`` free (SessionError if not)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise SessionError(f"--sessions {folder} is a file, not a folder: name a folder for the session files")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".smatui-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SessionError(
            f"cannot write session files into {folder}: {exc.strerror or exc} "
            "(read-only or no permission): choose another --sessions folder"
        ) from None
    if need_bytes > 0:
        free = shutil.disk_usage(folder).free
        if free < need_bytes:
            raise SessionError(
                f"{folder} has {free / 1e6:.1f} MB free but this run needs about {need_bytes / 1e6:.1f} MB: "
                "free some space or choose another --sessions folder"
            )
    return folder
