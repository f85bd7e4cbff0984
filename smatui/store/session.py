"""HDF5 session files: every sample, per-cycle summaries, events and every parameter of a run.

Written with SWMR (single writer, multiple readers) so the TUI or another process can read a file
while the run appends to it, and so a file whose writer was killed still opens (with ``swmr=True``)
holding every row up to the last flush. Rows are buffered and appended in blocks: one h5py append
costs ~0.3 ms, far too slow per step for a faster-than-real-time simulation. The schema is in
docs/session-format.md; ``FORMAT_VERSION`` changes whenever it does.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..core.errors import SmatuiError
from ..core.status import RunStatus

FORMAT_NAME = "smatui-session"
FORMAT_VERSION = 1
FLUSH_INTERVAL_S = 1.0  # wall-clock: at most this much recorded data is at risk in a host crash
BLOCK_ROWS = 2048

STATUS_RUNNING = RunStatus.RUNNING.value
RUN_STATUSES = tuple(s.value for s in RunStatus if s is not RunStatus.RUNNING)

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

EVENT_DTYPE = np.dtype([("t_s", "<f8"), ("kind", "S24"), ("message", "S232")])
CYCLE_DTYPE = np.dtype(
    [
        ("cycle", "<i4"),
        ("t_start_s", "<f8"),
        ("t_end_s", "<f8"),
        ("max_temp_c", "<f4"),
        ("f_max_n", "<f4"),
        ("t_f_max_s", "<f8"),
        ("window_start_s", "<f8"),
        ("window_end_s", "<f8"),
        ("n_samples", "<i4"),
        ("limited_fraction", "<f4"),
    ]
)


class SessionError(SmatuiError, RuntimeError):
    """A session file cannot be written or read as asked (message says what to do)."""


def check_plain_name(value: str, what: str = "bundle id") -> str:
    """Bundle ids and session names become file names: letters, digits, '_', '-', '.' only."""
    if not _NAME_RE.match(value or ""):
        raise SessionError(
            f"{what} '{value}' is not a plain name: use 1-64 letters, digits, '_', '-' or '.', starting with a letter or digit"
        )
    return value


def default_session_name(bundle: str, protocol: str, t_set_c: float | None, now: datetime | None = None) -> str:
    now = now or datetime.now()
    tset = "" if t_set_c is None else f"_{t_set_c:g}C"
    return f"{bundle}_{protocol}{tset}_{now:%Y%m%d-%H%M%S}"


def sample_dtype(n_channels: int) -> np.dtype:
    return np.dtype(
        [
            ("t_s", "<f8"),
            ("temp_c", "<f4", (n_channels,)),
            ("force_n", "<f4"),
            ("u_hat", "<f4"),
            ("u", "<f4"),
            ("limited", "u1"),
            ("cycle", "<i4"),
            ("phase", "i1"),
            ("lateness_s", "<f4"),
            ("channel_status", "u1", (n_channels,)),
            ("status", "<u2"),
            ("seq", "<u4"),
        ]
    )


def _to_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=_json_default)


def _json_default(o: Any):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot store {type(o).__name__} in a session")


class SessionWriter:
    """Append-only writer of one session file. Use as a context manager or call ``close``."""

    def __init__(self, path: str | os.PathLike, *, n_channels: int, metadata: dict, extra_series: dict | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise SessionError(f"session {self.path} already exists: choose another name, nothing was overwritten")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n_channels = n_channels
        self._dtype = sample_dtype(n_channels)
        self._buf = np.zeros(BLOCK_ROWS, dtype=self._dtype)
        self._n_buf = 0
        self._events: list[tuple] = []
        self._cycles: list[tuple] = []
        self._extra_bufs: dict[str, list] = {}
        self._last_flush = time.monotonic()
        self.samples_written = 0
        self._closed = False
        # 'x' refuses to overwrite even if the file appeared since the check above.
        self._f = h5py.File(self.path, "x", libver="latest")
        try:
            self._create(metadata, extra_series or {})
            self._f.swmr_mode = True
        except Exception:
            self._f.close()
            self.path.unlink(missing_ok=True)
            raise

    def _create(self, metadata: dict, extra_series: dict) -> None:
        f = self._f
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["program_version"] = __version__
        f.attrs["created_utc"] = datetime.now(UTC).isoformat(timespec="seconds")
        f.attrs["n_channels"] = self.n_channels
        for key, value in metadata.items():
            f.attrs[key] = _to_json(value)
        f.attrs["metadata_keys"] = _to_json(sorted(metadata))
        chunk = (BLOCK_ROWS,)
        f.create_dataset("samples", shape=(0,), maxshape=(None,), dtype=self._dtype, chunks=chunk)
        f.create_dataset("cycles", shape=(0,), maxshape=(None,), dtype=CYCLE_DTYPE, chunks=(128,))
        f.create_dataset("events", shape=(0,), maxshape=(None,), dtype=EVENT_DTYPE, chunks=(64,))
        # Written in place at the end; "running" in a file whose writer died.
        f.create_dataset("status", data=np.array(STATUS_RUNNING.ljust(16).encode(), dtype="S16"))
        series = f.create_group("series")
        for name, dtype in extra_series.items():
            series.create_dataset(name, shape=(0,), maxshape=(None,), dtype=np.dtype(dtype), chunks=(512,))
            self._extra_bufs[name] = []

    # --- appending ----------------------------------------------------------------------------------
    def append_sample(self, t_s, temps_c, force_n, u_hat, u, limited, cycle, phase, lateness_s, channel_status, status, seq) -> None:
        self._buf[self._n_buf] = (t_s, temps_c, force_n, u_hat, u, limited, cycle, phase, lateness_s, channel_status, status, seq)
        self._n_buf += 1
        if self._n_buf == BLOCK_ROWS or time.monotonic() - self._last_flush >= FLUSH_INTERVAL_S:
            self.flush()

    def append_series(self, name: str, row: tuple) -> None:
        """A row of an extra time series declared at creation (e.g. the lift's tracked displacement)."""
        self._extra_bufs[name].append(row)

    def add_cycle(self, **fields) -> None:
        self._cycles.append(tuple(fields.get(name, np.nan) for name in CYCLE_DTYPE.names))

    def event(self, t_s: float, kind: str, message: str = "") -> None:
        self._events.append((t_s, kind.encode()[:24], message.encode("utf-8")[:232]))
        self.flush()  # events are rare and precious

    def flush(self) -> None:
        if self._closed:
            return
        f = self._f
        if self._n_buf:
            _append(f["samples"], self._buf[: self._n_buf])
            self.samples_written += self._n_buf
            self._n_buf = 0
        if self._cycles:
            _append(f["cycles"], np.array(self._cycles, dtype=CYCLE_DTYPE))
            self._cycles = []
        if self._events:
            _append(f["events"], np.array(self._events, dtype=EVENT_DTYPE))
            self._events = []
        for name, rows in self._extra_bufs.items():
            if rows:
                ds = f["series"][name]
                _append(ds, np.array(rows, dtype=ds.dtype))
                rows.clear()
        f.flush()
        self._last_flush = time.monotonic()

    def close(self, status: str) -> None:
        if self._closed:
            return
        if status not in RUN_STATUSES:
            raise ValueError(f"unknown run status {status!r}")
        try:
            self.flush()
            self._f["status"][()] = np.array(status.ljust(16).encode(), dtype="S16")
            self._f.flush()
        finally:
            self._closed = True
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._closed:
            self.close("completed" if exc_type is None else "fault")


def _append(ds: h5py.Dataset, rows: np.ndarray) -> None:
    n = ds.shape[0]
    ds.resize((n + len(rows),))
    ds[n:] = rows


@dataclass
class Session:
    """A session file read back (complete, still being written, or left by a crashed writer)."""

    path: Path
    attrs: dict
    samples: np.ndarray
    cycles: np.ndarray
    events: list[dict]
    status: str
    series: dict

    @property
    def metadata(self) -> dict:
        return self.attrs

    def meta(self, key: str, default=None):
        return self.attrs.get(key, default)

    @property
    def interrupted(self) -> bool:
        """The writer never closed the file (host crash or kill): data up to the last flush is there."""
        return self.status == STATUS_RUNNING


def read_session(path: str | os.PathLike) -> Session:
    path = Path(path)
    if not path.is_file():
        raise SessionError(f"no session file at {path}: check the path")
    try:
        # swmr=True opens files being written and files whose writer was killed (plain 'r' does not).
        with h5py.File(path, "r", swmr=True) as f:
            if f.attrs.get("format") != FORMAT_NAME:
                raise SessionError(f"{path} is not a smatui session file (no '{FORMAT_NAME}' format mark)")
            version = int(f.attrs.get("format_version", 0))
            if version > FORMAT_VERSION:
                raise SessionError(f"{path} uses session format {version}, newer than this smatui ({FORMAT_VERSION}): upgrade smatui")
            attrs = {}
            for key, value in f.attrs.items():
                if isinstance(value, bytes):
                    value = value.decode()
                if isinstance(value, str) and key not in ("format", "created_utc", "program_version"):
                    try:
                        value = json.loads(value)
                    except ValueError:
                        pass
                elif isinstance(value, np.generic):
                    value = value.item()
                attrs[key] = value
            samples = f["samples"][...]
            cycles = f["cycles"][...]
            events = [
                {"t_s": float(e["t_s"]), "kind": e["kind"].decode(), "message": e["message"].decode("utf-8", "replace")}
                for e in f["events"][...]
            ]
            status = f["status"][()].decode().strip()
            series = {name: f["series"][name][...] for name in f["series"]} if "series" in f else {}
    except OSError as exc:
        raise SessionError(f"cannot read session {path}: {exc}; the file may be damaged") from exc
    return Session(path, attrs, samples, cycles, events, status, series)


def is_session_file(path: Path) -> bool:
    return path.suffix == ".h5" and path.is_file()


def nan_to_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)
