"""The bundle registry: one JSON file beside the sessions, a record per SMA bundle.

A record holds what the technician registered (wire, thermocouples, limb, fabrication date, operator,
notes), the outcome of every hot-swap check, the accepted thermal model, and its history (sessions,
cycles done, highest T_SET).

Several runs may share one sessions folder, so every read-modify-write holds a file lock
(``.bundles.json.lock``) and writes a temporary file that atomically replaces the old registry (mode 0644).
A writer killed mid-write leaves at most a stale temporary file, removed by the next writer under the lock.
The history is rebuildable from the session files (``reindex``), e.g. after a kill between closing a
session and recording it, or when the registry file is corrupt.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path

from filelock import FileLock, Timeout

from .locks import exclusive
from .session import SessionError, check_plain_name

LOCK_TIMEOUT_S = 30.0
REGISTRY_MODE = 0o644
_TMP_PREFIX = ".bundles-"

REGISTRY_NAME = "bundles.json"
DEFAULT_WIRE = "Dynalloy Flexinol HT 90 degC, 0.020 in, coiled"

BUNDLE_STATES = ("registered", "checked", "calibrated", "lifted", "fatigued", "retired")


@dataclass
class BundleRecord:
    id: str
    wire: str = DEFAULT_WIRE
    thermocouples: list[str] = field(default_factory=lambda: ["ch0"])
    limb: str = ""
    fabricated: str = ""  # ISO date
    operator: str = ""
    notes: str = ""
    state: str = "registered"
    checks: list[dict] = field(default_factory=list)  # {"step", "ok", "detail", "at"}
    model: dict | None = None  # accepted calibration (ThermalModel.to_dict plus fit errors)
    sessions: list[str] = field(default_factory=list)
    cycles_done: int = 0
    highest_t_set_c: float | None = None
    registered_at: str = ""
    sim_state: list | None = None  # simulated rig only: the wires' fatigue state, so the bundle ages across sessions

    def to_dict(self) -> dict:
        return asdict(self)


class BundleRegistry:
    def __init__(self, sessions_dir: str | os.PathLike) -> None:
        self.dir = Path(sessions_dir)
        self.path = self.dir / REGISTRY_NAME
        self._lock_path = self.dir / f".{REGISTRY_NAME}.lock"

    # --- reading ------------------------------------------------------------------------------------
    def load(self) -> dict[str, BundleRecord]:
        if not self.path.exists():
            return {}
        try:
            raw = json.loads(self.path.read_text())
            if not isinstance(raw, dict) or not isinstance(raw.get("bundles", {}), dict):
                raise ValueError("not a smatui bundle registry")
            known = set(BundleRecord.__dataclass_fields__)
            return {
                bid: BundleRecord(**{k: v for k, v in rec.items() if k in known})
                for bid, rec in raw.get("bundles", {}).items()
            }
        except (OSError, ValueError, TypeError, AttributeError) as exc:
            reason = str(exc).splitlines()[0][:80] if str(exc) else type(exc).__name__
            raise SessionError(
                f"bundle registry {self.path} is unreadable ({reason}): "
                f"rebuild it with 'smatui sessions reindex --sessions {self.dir}'"
            ) from None

    def get(self, bundle_id: str) -> BundleRecord | None:
        return self.load().get(bundle_id)

    # --- writing (always under the lock) ------------------------------------------------------------
    @contextmanager
    def locked(self):
        """Hold the registry lock (other processes wait up to LOCK_TIMEOUT_S)."""
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            lock = FileLock(self._lock_path, timeout=LOCK_TIMEOUT_S, mode=REGISTRY_MODE)
            lock.acquire()
        except Timeout:
            raise SessionError(
                f"bundle registry {self.path} stayed locked for {LOCK_TIMEOUT_S:.0f} s: "
                f"is another smatui stuck? remove {self._lock_path} if none runs"
            ) from None
        except OSError as exc:
            raise SessionError(f"cannot write the bundle registry in {self.dir}: {exc.strerror or exc}") from None
        try:
            self._remove_stale_temps()
            yield
        finally:
            lock.release()

    def update(
        self, bundle_id: str, change: Callable[[BundleRecord | None], BundleRecord | None]
    ) -> BundleRecord | None:
        """Read-modify-write one record under the lock; ``change`` gets the current record (or None)."""
        check_plain_name(bundle_id)
        with self.locked():
            bundles = self.load()
            record = change(bundles.get(bundle_id))
            if record is not None:
                check_plain_name(record.id)
                bundles[record.id] = record
                self._write(bundles)
            return record

    def save(self, record: BundleRecord) -> None:
        check_plain_name(record.id)
        self.update(record.id, lambda _current: record)

    def register(self, record: BundleRecord) -> BundleRecord:
        check_plain_name(record.id)

        def change(current):
            if current is not None:
                raise SessionError(f"bundle '{record.id}' is already registered: choose a new id for a new bundle")
            record.registered_at = record.registered_at or datetime.now().isoformat(timespec="seconds")
            return record

        self.update(record.id, change)
        return record

    def record_session(
        self,
        bundle_id: str,
        session_path: Path,
        cycles: int,
        t_set_c: float | None,
        protocol: str,
        sim_state: list | None = None,
    ) -> None:
        """Add a finished session to the bundle's history (creates a minimal record for unregistered ids)."""

        def change(rec):
            rec = rec or BundleRecord(id=bundle_id, registered_at=datetime.now().isoformat(timespec="seconds"))
            if str(session_path) in rec.sessions:
                return rec  # already recorded (a reindex got there first)
            _add_history(rec, str(session_path), cycles, t_set_c, protocol)
            if sim_state is not None:
                rec.sim_state = sim_state
            return rec

        self.update(bundle_id, change)

    def _write(self, bundles: dict[str, BundleRecord]) -> None:
        doc = {
            "format": "smatui-bundles",
            "format_version": 1,
            "bundles": {k: v.to_dict() for k, v in sorted(bundles.items())},
        }
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=_TMP_PREFIX, suffix=".json")
            with os.fdopen(fd, "w") as fh:
                os.fchmod(fh.fileno(), REGISTRY_MODE)  # mkstemp makes 0600; the registry is for the whole lab
                json.dump(doc, fh, indent=2, sort_keys=True)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
            tmp = None
        except OSError as exc:
            raise SessionError(
                f"cannot write the bundle registry {self.path}: {exc.strerror or exc}; "
                f"the sessions are safe, run 'smatui sessions reindex --sessions {self.dir}' later"
            ) from None
        finally:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)

    def _remove_stale_temps(self) -> None:
        # Only a writer holding the lock makes temporary files, so any found now were left by a killed one.
        for stale in self.dir.glob(f"{_TMP_PREFIX}*.json"):
            stale.unlink(missing_ok=True)

    # --- one run per bundle -------------------------------------------------------------------------
    def bundle_in_use(self, bundle_id: str):
        """Hold the bundle for one run: a second run on the same bundle (same folder) is refused at once."""
        check_plain_name(bundle_id)
        return exclusive(
            self.dir / f".{bundle_id}.run.lock",
            f"bundle {bundle_id} is in use by another run in {self.dir}: wait for it to end "
            "(one bundle cannot run two trials at once)",
        )


def _add_history(rec: BundleRecord, session: str, cycles: int, t_set_c: float | None, protocol: str) -> None:
    rec.sessions.append(session)
    if protocol in ("fatigue", "lift"):
        rec.cycles_done += int(cycles)
        if t_set_c is not None:
            rec.highest_t_set_c = max(t_set_c, rec.highest_t_set_c or t_set_c)
        if protocol == "fatigue" and cycles > 0:
            rec.state = "fatigued"
        elif protocol == "lift" and cycles > 0 and rec.state in ("registered", "checked", "calibrated"):
            rec.state = "lifted"  # its wires have run cycles: no longer a fresh bundle for a trial
