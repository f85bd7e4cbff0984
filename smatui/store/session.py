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
import struct
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from itertools import chain
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..core.errors import SmatuiError
from ..core.status import RunStatus
from .rows import RowBuffer
from .safe_open import DamagedFileError, open_swmr

FORMAT_NAME = "smatui-session"
FORMAT_VERSION = 1
FLUSH_INTERVAL_S = 1.0  # wall-clock: at most this much recorded data is at risk in a host crash
BLOCK_ROWS = 2048

STATUS_RUNNING = RunStatus.RUNNING.value
RUN_STATUSES = tuple(s.value for s in RunStatus if s is not RunStatus.RUNNING)

NAME_MAX = 64
_NAME_RE = re.compile(rf"[A-Za-z0-9][A-Za-z0-9_.-]{{0,{NAME_MAX - 1}}}")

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
        ("model_rmse_c", "<f4"),  # one-step error of the thermal model over the cycle (model-drift watchdog)
        ("model_max_err_c", "<f4"),
        ("hold_max_c", "<f4"),  # the hold's highest reading, and whether it stayed short of T_SET
        ("hold_below_set", "u1"),
        ("heating_gain", "<f4"),  # the share of the model's heating the readings showed over the cycle
    ]
)
_CYCLE_DEFAULTS = {"hold_below_set": 0}  # fields a caller may leave out that cannot be NaN


class SessionError(SmatuiError, RuntimeError):
    """A session file cannot be written or read as asked (message says what to do)."""


class SessionWriteError(SessionError):
    """Writing a session failed (full disk, I/O error): rows up to the last good flush are kept."""

    def __init__(self, message: str, *, disk_full: bool = False):
        super().__init__(message)
        self.disk_full = disk_full


def earlier_piece_paths(piece: Path, resumed_from: str) -> tuple[Path, Path]:
    """Where the piece a resumed session names (``resumed_from``) may be: as written, else by its file name
    beside ``piece`` (a sessions folder moved or copied since). The caller picks the first it can use."""
    named = Path(resumed_from)
    return named, Path(piece).parent / named.name


def check_plain_name(value: str, what: str = "bundle id") -> str:
    """Bundle ids and session names become file names: letters, digits, '_', '-', '.' only."""
    # fullmatch: '$' would accept a trailing newline and create 's1\n.h5'.
    if not isinstance(value, str) or not _NAME_RE.fullmatch(value):
        shown = repr(value) if isinstance(value, str) and not value.isprintable() else f"'{value}'"
        if isinstance(value, str) and len(value) > NAME_MAX:
            raise SessionError(
                f"{what} {shown[:40]}... is not a plain name: it is {len(value)} characters long, use at most "
                f"{NAME_MAX}"
            )
        raise SessionError(
            f"{what} {shown} is not a plain name: use 1-{NAME_MAX} letters, digits, '_', '-' or '.', starting with a "
            "letter or digit"
        )
    return value


def default_session_name(bundle: str, protocol: str, t_set_c: float | None, now: datetime | None = None) -> str:
    """'<bundle>_<protocol>[_<T>C]_<time>', the bundle part shortened so the name stays a plain name."""
    now = now or datetime.now()
    tset = "" if t_set_c is None else f"_{t_set_c:g}C"
    tail = f"_{protocol}{tset}_{now:%Y%m%d-%H%M%S}"
    # The full bundle id is in the file's metadata; the name only has to be unique and readable.
    return bundle[: max(1, NAME_MAX - len(tail))] + tail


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


def _read_column(values: tuple, read_as: np.dtype) -> np.ndarray:
    """Python numbers as an array of ``read_as``, exactly as ``np.fromiter`` reads them.

    struct packs plain floats and ints at a tenth of numpy's cost per item (it reads each number's C value,
    where numpy works out every item's type); whatever struct refuses (a numpy bool, a float where an integer
    goes, a number beyond 64 bits) and integers outside ``read_as`` go to fromiter, which decides as it always did.
    """
    count = len(values)
    is_float = read_as.kind == "f"
    try:
        # Native layout ("@"): one type throughout, so no padding, and each item is a plain C store.
        packed = struct.pack(f"@{count}{'d' if is_float else 'q'}", *values)
    except (struct.error, OverflowError, TypeError):
        return np.fromiter(values, read_as, count)
    array = np.frombuffer(packed, np.float64 if is_float else np.int64)
    if not is_float and count:
        limits = np.iinfo(read_as)
        if array.min() < limits.min or array.max() > limits.max:
            return np.fromiter(values, read_as, count)  # raises, naming the value that does not fit
    return array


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

    def __init__(
        self, path: str | os.PathLike, *, n_channels: int, metadata: dict, extra_series: dict | None = None
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise SessionError(f"session {self.path} already exists: choose another name, nothing was overwritten")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SessionError(f"cannot create the sessions folder {self.path.parent}: {exc.strerror or exc}") from None
        self.n_channels = n_channels
        self._dtype = sample_dtype(n_channels)
        # Rows wait as tuples and become one array per flush, column by column: a structured-array row
        # assignment costs about a microsecond, which a faster-than-real-time run pays every period.
        # (The control loop adds its rows to this buffer directly: see rows.py.)
        self.sample_rows = RowBuffer(BLOCK_ROWS, FLUSH_INTERVAL_S)
        self._events: list[tuple] = []
        self._cycles: list[tuple] = []
        self._extra_bufs: dict[str, list] = {}
        self.samples_written = 0
        self._closed = False
        self._broken: str | None = None
        self._disk_full = False
        self._datasets: dict[str, h5py.Dataset] = {}
        self._written: dict[str, int] = {}
        self._good: dict[str, int] = {}
        # 'x' refuses to overwrite even if the file appeared since the check above (two runs, one name).
        try:
            self._f = h5py.File(self.path, "x", libver="latest")
        except FileExistsError:
            raise SessionError(
                f"session {self.path} already exists: choose another name, nothing was overwritten"
            ) from None
        except OSError as exc:
            if self.path.exists() and "exist" in str(exc).lower():
                raise SessionError(
                    f"session {self.path} already exists: choose another name, nothing was overwritten"
                ) from None
            raise SessionWriteError(
                f"cannot create session {self.path}: {exc}: check the folder's permissions and free space"
            ) from None
        try:
            self._create(metadata, extra_series or {})
            self._f.swmr_mode = True
            self._f.flush()
        except BaseException as exc:  # Ctrl+C included: no half-made file is left behind
            with _quiet_h5py():
                self._datasets.clear()
                try:
                    self._f.close()
                except (OSError, RuntimeError, ValueError):
                    pass
            self.path.unlink(missing_ok=True)
            if isinstance(exc, (OSError, RuntimeError)):
                raise SessionWriteError(
                    f"cannot create session {self.path}: {exc}: check the free space", disk_full="28" in str(exc)
                ) from None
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
        # Handles kept open: each is flushed explicitly so that a failed write raises here.
        for name in ("samples", "cycles", "events", *(f"series/{n}" for n in extra_series)):
            self._datasets[name] = f[name]
            self._written[name] = 0

    # --- appending ----------------------------------------------------------------------------------
    def append_sample(
        self, t_s, temps_c, force_n, u_hat, u, limited, cycle, phase, lateness_s, channel_status, status, seq
    ) -> None:
        row = (t_s, temps_c, force_n, u_hat, u, limited, cycle, phase, lateness_s, channel_status, status, seq)
        if self.sample_rows.add(row):
            self.flush()

    def _sample_block(self, rows: list[tuple]) -> np.ndarray:
        """The buffered rows as one structured array: the same values a row-by-row assignment stores."""
        n = len(rows)
        dtype = self._dtype
        block = np.empty(n, dtype=dtype)
        for name, column in zip(dtype.names or (), zip(*rows)):  # a structured dtype: names is set
            field = dtype[name]
            base = field.base
            first = column[0]
            # Floats are read as float64 and cast once, as the assignment rounds them; integers out of the
            # field's range still raise.
            read_as = np.dtype(np.float64) if base.kind == "f" else base
            if base.kind in "iub" and column.count(first) == n:
                block[name] = first  # one value for the whole block (status bits, channel flags): set once
            elif field.shape:
                width = field.shape[0]
                if set(map(len, column)) != {width}:
                    raise ValueError(f"sample rows carry {name} of {sorted(set(map(len, column)))} values, not {width}")
                block[name] = _read_column(tuple(chain.from_iterable(column)), read_as).reshape(n, width)
            else:
                block[name] = _read_column(column, read_as)
        return block

    def append_series(self, name: str, row: tuple) -> None:
        """A row of an extra time series declared at creation (e.g. the lift's tracked displacement)."""
        self._extra_bufs[name].append(row)

    def add_cycle(self, **fields) -> None:
        self._cycles.append(
            tuple(fields.get(name, _CYCLE_DEFAULTS.get(name, np.nan)) for name in CYCLE_DTYPE.names or ())
        )

    def event(self, t_s: float, kind: str, message: str = "") -> None:
        self._events.append((t_s, kind.encode()[:24], message.encode("utf-8")[:232]))
        self.flush()  # events are rare and precious

    def flush(self) -> None:
        """Write every buffered row and make HDF5 write it to disk; any failure raises SessionWriteError."""
        if self._closed:
            return
        if self._broken is not None:
            raise SessionWriteError(self._broken, disk_full=self._disk_full)
        f = self._f
        # Rows become arrays first: a value that does not fit the schema is a bug, not a disk failure.
        blocks = []
        if self.sample_rows.rows:
            blocks.append(("samples", self._sample_block(self.sample_rows.rows)))
        if self._cycles:
            blocks.append(("cycles", np.array(self._cycles, dtype=CYCLE_DTYPE)))
        if self._events:
            blocks.append(("events", np.array(self._events, dtype=EVENT_DTYPE)))
        for name, rows in self._extra_bufs.items():
            if rows:
                blocks.append((f"series/{name}", np.array(rows, dtype=self._datasets[f"series/{name}"].dtype)))
        self.sample_rows.take()
        self._cycles = []
        self._events = []
        for rows in self._extra_bufs.values():
            rows.clear()
        try:
            for name, block in blocks:
                self._append(name, block)
            # h5py reports a failed chunk write only when a dataset handle is flushed or closed (and a close
            # in a destructor is swallowed), so every dataset is flushed here, where an error can be seen.
            for ds in self._datasets.values():
                ds.flush()
            f.flush()
        except (OSError, RuntimeError, ValueError) as exc:
            self._fail(exc)
        self._good = dict(self._written)
        self.samples_written = self._written["samples"]
        self.sample_rows.flushed()

    def _append(self, name: str, rows: np.ndarray) -> None:
        ds = self._datasets[name]
        n = self._written[name]
        ds.resize((n + len(rows),))
        ds[n:] = rows
        self._written[name] = n + len(rows)

    def _fail(self, exc: BaseException) -> None:
        self._drop_unwritten()
        text = str(exc)
        self._disk_full = "errno = 28" in text or "No space left" in text or getattr(exc, "errno", None) == 28
        what = "the disk is full" if self._disk_full else f"write failed ({text.splitlines()[0][:120]})"
        self._broken = (
            f"cannot write session {self.path}: {what}; the rows of the last good flush "
            f"({self.samples_written} samples) are kept: free some space or use another --sessions folder"
        )
        raise SessionWriteError(self._broken, disk_full=self._disk_full) from None

    @property
    def broken(self) -> str | None:
        """Why writing failed (None while every flush succeeded)."""
        return self._broken

    def close(self, status: str) -> None:
        """Flush and mark the run's status. A writer that failed records 'fault' (never 'completed')."""
        if self._closed:
            return
        if status not in RUN_STATUSES:
            raise ValueError(f"unknown run status {status!r}")
        try:
            if self._broken is None:
                try:
                    self.flush()
                except SessionWriteError:
                    pass
            if self._broken is None:
                self._set_status(status)
                self._f.flush()
            else:
                with _quiet_h5py():
                    self._last_words()
        except (OSError, RuntimeError, ValueError) as exc:
            with _quiet_h5py():
                try:
                    self._fail(exc)
                except SessionWriteError:
                    pass
        finally:
            self._closed = True
            with _quiet_h5py():
                self._datasets.clear()
                try:
                    self._f.close()
                except (OSError, RuntimeError, ValueError):
                    pass
        if self._broken is not None:
            raise SessionWriteError(self._broken, disk_full=self._disk_full)

    def _drop_unwritten(self) -> None:
        """Shrink each dataset back to its last good flush, so no dirty chunk is left for a destructor to retry."""
        for name, ds in self._datasets.items():
            try:
                if ds.shape[0] != self._good.get(name, 0):
                    ds.resize((self._good.get(name, 0),))
            except (OSError, RuntimeError, ValueError):
                pass

    def _last_words(self) -> None:
        """After a failed write: mark the file 'fault' and keep the pending events, if the disk allows."""
        try:  # the status lives in place (no new space), so it is often still writable on a full disk
            self._set_status("fault")
            self._f.flush()
        except (OSError, RuntimeError, ValueError):
            return
        if self._events:
            try:
                ds = self._datasets["events"]
                n = ds.shape[0]
                ds.resize((n + len(self._events),))
                ds[n:] = np.array(self._events, dtype=EVENT_DTYPE)
                ds.flush()
                self._f.flush()
            except (OSError, RuntimeError, ValueError):
                try:  # never leave event rows that would read back as zeros
                    ds.resize((n,))
                except (OSError, RuntimeError, ValueError):
                    pass

    def _set_status(self, status: str) -> None:
        self._f["status"][()] = np.array(status.ljust(16).encode(), dtype="S16")

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._closed:
            self.close("completed" if exc_type is None else "fault")


@contextmanager
def _quiet_h5py():
    """Mute h5py's 'Exception ignored in ObjectID.__dealloc__' reports while a failed file is let go.

    Those repeat a write failure the writer already saw through its explicit flushes.
    """
    # Cython prints these through sys.excepthook (the traceback) and then sys.unraisablehook.
    old = sys.unraisablehook, sys.excepthook
    sys.unraisablehook = lambda unraisable: None
    sys.excepthook = lambda *exc_info: None
    try:
        yield
    finally:
        sys.unraisablehook, sys.excepthook = old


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
    zero_rows_from: int | None = field(default=None)  # first of the trailing rows that read as zeros

    @property
    def metadata(self) -> dict:
        return self.attrs

    def meta(self, key: str, default=None):
        return self.attrs.get(key, default)

    @property
    def interrupted(self) -> bool:
        """The writer never closed the file (host crash or kill): data up to the last flush is there."""
        return self.status == STATUS_RUNNING


def _decode_attrs(f: h5py.File) -> dict:
    attrs = {}
    for key, value in f.attrs.items():
        if isinstance(value, bytes):
            value = value.decode("utf-8", "replace")
        if isinstance(value, str) and key not in ("format", "created_utc", "program_version"):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        elif isinstance(value, np.generic):
            value = value.item()
        attrs[key] = value
    return attrs


def _format_version(path: Path, raw) -> int:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    try:
        version = int(raw)
        if version != float(raw):
            raise ValueError
    except (TypeError, ValueError):
        raise SessionError(
            f"{path}: format_version {raw!r} is not a whole number: the file was not written by smatui"
        ) from None
    if version > FORMAT_VERSION:
        raise SessionError(
            f"{path} uses session format {version}, newer than this smatui ({FORMAT_VERSION}): upgrade smatui"
        )
    if version < 1:
        raise SessionError(f"{path}: format_version {version} is not a smatui session format")
    return version


def zero_filled_from(samples: np.ndarray) -> int | None:
    """Index of the first of the trailing rows whose bytes are all zero (None when there are none).

    A real row after the first always has t_s > 0; a file copied half-way (or written to a full disk)
    reads its missing chunks back as zeros.
    """
    if len(samples) < 2:
        return None
    raw = np.ascontiguousarray(samples).view(np.uint8).reshape(len(samples), samples.dtype.itemsize)
    nonzero = np.asarray(raw.any(axis=1))
    nonzero[0] = True
    last = int(np.flatnonzero(nonzero)[-1])
    zeros_inside = not nonzero[: last + 1].all()
    if last == len(samples) - 1 and not zeros_inside:
        return None
    return int(np.flatnonzero(~nonzero)[0])


def read_session(path: str | os.PathLike) -> Session:
    """Read a whole session; every problem raises SessionError naming the file (never hangs on a cut file)."""
    path = Path(path)
    if not path.is_file():
        raise SessionError(f"no session file at {path}: check the path")
    try:
        # swmr=True opens files being written and files whose writer was killed (plain 'r' does not);
        # open_swmr checks the file is whole first, because a truncated one hangs the SWMR open.
        with open_swmr(path) as f:
            if f.attrs.get("format") not in (FORMAT_NAME, FORMAT_NAME.encode()):
                raise SessionError(f"{path} is not a smatui session file (no '{FORMAT_NAME}' format mark)")
            _format_version(path, f.attrs.get("format_version", 0))
            missing = [name for name in ("samples", "cycles", "events", "status") if name not in f]
            if missing:
                raise SessionError(
                    f"{path} has the session format mark but no {', '.join(missing)} dataset: "
                    "the file is incomplete; copy it again or remove it"
                )
            attrs = _decode_attrs(f)
            samples = f["samples"][...]
            cycles = f["cycles"][...]
            events = [
                {
                    "t_s": float(e["t_s"]),
                    "kind": e["kind"].decode("utf-8", "replace"),
                    "message": e["message"].decode("utf-8", "replace"),
                }
                for e in f["events"][...]
            ]
            raw_status = f["status"][()]
            status = (
                raw_status.decode("utf-8", "replace") if isinstance(raw_status, bytes) else str(raw_status)
            ).strip()
            series = {name: f["series"][name][...] for name in f["series"]} if "series" in f else {}
    except DamagedFileError as exc:
        raise SessionError(f"{exc}") from None
    except SessionError:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
        raise SessionError(f"cannot read session {path}: {exc}; the file may be damaged") from None
    for name in ("t_s", "temp_c", "cycle", "phase", "force_n"):
        if samples.dtype.names is None or name not in samples.dtype.names:
            raise SessionError(f"{path}: samples lack the '{name}' column: not a smatui session layout")
    return Session(path, attrs, samples, cycles, events, status, series, zero_filled_from(samples))


def nan_to_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)
