"""Notes added to a closed session file: figures known only at the end (final link statistics, the fit)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py


def add_session_attrs(session_path: Path, attrs: dict) -> None:
    """Store each value as a JSON attribute of the session (sorted keys, like the metadata)."""
    with h5py.File(session_path, "a") as f:
        for key, value in attrs.items():
            f.attrs[key] = json.dumps(value, sort_keys=True, default=str)
