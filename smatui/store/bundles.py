"""The bundle registry: one JSON file beside the sessions, a record per SMA bundle.

A record holds what the technician registered (wire, thermocouples, limb, fabrication date, operator,
notes), the outcome of every hot-swap check, the accepted thermal model, and its history (sessions,
cycles done, highest T_SET). Writes go to a temporary file that replaces the old one, so a crash
mid-write never leaves a half-written registry.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path

from .session import SessionError, check_plain_name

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

    def load(self) -> dict[str, BundleRecord]:
        if not self.path.exists():
            return {}
        try:
            raw = json.loads(self.path.read_text())
        except (OSError, ValueError) as exc:
            raise SessionError(f"bundle registry {self.path} is unreadable ({exc}): restore it from a backup or move it aside") from exc
        known = set(BundleRecord.__dataclass_fields__)
        return {bid: BundleRecord(**{k: v for k, v in rec.items() if k in known}) for bid, rec in raw.get("bundles", {}).items()}

    def get(self, bundle_id: str) -> BundleRecord | None:
        return self.load().get(bundle_id)

    def save(self, record: BundleRecord) -> None:
        check_plain_name(record.id)
        bundles = self.load()
        bundles[record.id] = record
        self._write(bundles)

    def register(self, record: BundleRecord) -> BundleRecord:
        check_plain_name(record.id)
        if self.get(record.id) is not None:
            raise SessionError(f"bundle '{record.id}' is already registered: choose a new id for a new bundle")
        record.registered_at = record.registered_at or datetime.now().isoformat(timespec="seconds")
        self.save(record)
        return record

    def record_session(self, bundle_id: str, session_path: Path, cycles: int, t_set_c: float | None, protocol: str,
                       sim_state: list | None = None) -> None:
        """Add a finished session to the bundle's history (creates a minimal record for unregistered ids)."""
        rec = self.get(bundle_id) or BundleRecord(id=bundle_id, registered_at=datetime.now().isoformat(timespec="seconds"))
        rec.sessions.append(str(session_path))
        if protocol in ("fatigue", "lift"):
            rec.cycles_done += int(cycles)
            if t_set_c is not None:
                rec.highest_t_set_c = max(t_set_c, rec.highest_t_set_c or t_set_c)
            if protocol == "fatigue" and cycles > 0:
                rec.state = "fatigued"
            elif protocol == "lift" and cycles > 0 and rec.state in ("registered", "checked", "calibrated"):
                rec.state = "lifted"  # its wires have run cycles: no longer a fresh bundle for a trial
        if sim_state is not None:
            rec.sim_state = sim_state
        self.save(rec)

    def _write(self, bundles: dict[str, BundleRecord]) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        doc = {"format": "smatui-bundles", "format_version": 1, "bundles": {k: v.to_dict() for k, v in sorted(bundles.items())}}
        fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=".bundles-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump(doc, fh, indent=2, sort_keys=True)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
