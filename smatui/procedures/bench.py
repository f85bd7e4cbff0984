"""The bench service: the set-up and book-keeping both front ends share, so each only gathers parameters
and shows results.

It makes the clock, opens the rig, chooses the thermal model (and says where it came from), holds a bundle
for one run (``hold_bundle``: the per-bundle run lock), puts a bundle's simulated wires on the rig with the
fatigue they had, attaches the lift load, accepts a calibration for a bundle, and records a session's outcome
in the registry. Nothing here prints.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.clock import AdvancesTime, Clock, FollowsWallWhenIdle, RealClock, make_sim_clock
from ..core.errors import CalibrationError, SmatuiError
from ..core.model import ModelError, ThermalModel
from ..rig.base import Rig, RigError
from ..rig.capabilities import HasNominalModel, HasSimulatedTip, SimulatedBundle
from ..rig.factory import open_rig as _open_backend
from ..store.bundles import BundleRecord, BundleRegistry
from ..store.session import SessionError

if TYPE_CHECKING:  # control.calibration needs scipy (a second of imports): `smatui run` must not pay for it
    from ..control.calibration import CalibrationResult


class BenchError(SmatuiError, ValueError):
    """A bench set-up that cannot be done as asked; the message says what to do. Nothing was run."""


@dataclass(frozen=True)
class ModelChoice:
    """The thermal model a run uses and where it came from."""

    model: ThermalModel
    source: str  # "file:<path>", "bundle:<id>", "nominal:<backend>" or "paper" (stored in the session)
    problem: str = ""  # why a better model was passed over (a stored model that is unusable)
    doc: dict | None = None  # the model's JSON (file or bundle): its calibration's t_max_seen_c, checks, ...

    @property
    def free_run_rmse_c(self) -> float | None:
        """The calibration's held-out free-run error (the larger of overall and over the heating), when known."""
        doc = self.doc or {}
        errors = [doc.get(k) for k in ("free_run_rmse_c", "free_run_rmse_heating_c")]
        known = [float(e) for e in errors if isinstance(e, (int, float)) and math.isfinite(e) and e > 0]
        return max(known) if known else None

    def loop_options(self) -> dict:
        """What the loop takes from the choice: the measured model error sets the response check's bound
        (control/plausibility.py); without one the check uses its documented default."""
        rmse = self.free_run_rmse_c
        return {"free_run_rmse_c": rmse} if rmse is not None else {}

    @property
    def kind(self) -> str:
        """ "file", "bundle", "nominal" or "paper"."""
        return self.source.split(":", 1)[0]


def make_clock(rig_kind: str, speed: float | str | None) -> Clock:
    """The loop's clock: virtual ("max" or None), real time (1) or paced N times real time on the simulated rig,
    else real time."""
    if rig_kind != "sim":
        if speed not in (None, 1, 1.0):
            raise BenchError(f"--speed only applies to the simulated rig; the {rig_kind} rig runs in real time")
        return RealClock()
    return make_sim_clock(speed)  # paced at a speed factor: host stalls cannot trip the simulated watchdog


def advance_idle(clock: Clock, dt_s: float) -> None:
    """Between procedures simulated time follows the screen's polls (a real clock runs on by itself): the
    virtual clock by ``dt_s``, a paced one up to the wall clock (a wire seen cooling keeps cooling)."""
    if clock.is_virtual and isinstance(clock, AdvancesTime):
        clock.advance(dt_s)
    elif isinstance(clock, FollowsWallWhenIdle):
        clock.advance_idle()


def open_rig(
    rig_kind: str,
    clock: Clock,
    *,
    seed: int = 0,
    port: str | None = None,
    bundle: str | None = None,
    lift: bool = False,
) -> Rig:
    """A connected rig. On the simulated rig ``bundle`` draws that bundle's own wires, ``lift`` hangs the 50 g load."""
    options: dict = {}
    if rig_kind == "sim":
        if bundle:
            options["bundle_key"] = bundle  # each simulated bundle is its own physical draw
        if lift:
            from ..rig.plant import LiftParams

            options["lift"] = LiftParams()
    try:
        return _open_backend(rig_kind, clock=clock, seed=seed, port=port, **options)
    except RigError as exc:
        raise BenchError(str(exc)) from None


def _read_model_file(path: str | Path) -> tuple[ThermalModel, dict]:
    """A model JSON as ``smatui calibrate --json`` or ``--save-model`` writes it, and the JSON itself."""
    try:
        doc = json.loads(Path(path).read_text())
        model = ThermalModel.from_dict(doc)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise BenchError(f"cannot use model file {path}: {exc}") from None
    if doc.get("accepted") is False:  # e.g. saved from a refused 'calibrate --json'; older files have no flag
        failed = [str(c.get("detail", "?")) for c in doc.get("checks", []) if not c.get("ok", True)]
        raise BenchError(
            f"model file {path} holds a refused calibration ({'; '.join(failed) or 'see its checks'}): "
            "recalibrate the wire"
        )
    return model, doc


def choose_model(
    rig: Rig, record: BundleRecord | None, *, channel: int = 0, model_file: str | None = None, strict: bool = True
) -> ModelChoice:
    """The model for a run: a file if given, else the bundle's accepted calibration, else the rig's nominal
    model, else the paper's coefficients.

    A stored model that is unusable raises ``BenchError`` when ``strict`` (the CLI); otherwise (the TUI, which
    shows it) the paper's model is chosen and ``problem`` says why.
    """
    if model_file:
        model, doc = _read_model_file(model_file)
        return ModelChoice(model, f"file:{model_file}", doc=doc)
    if record is not None and record.model:
        try:
            return ModelChoice(ThermalModel.from_dict(record.model), f"bundle:{record.id}", doc=record.model)
        except ModelError as exc:
            if strict:
                raise BenchError(f"bundle {record.id}'s stored model is unusable ({exc}): recalibrate it") from None
            return ModelChoice(ThermalModel.paper(), "paper", f"the stored model is unusable ({exc}): recalibrate")
    if isinstance(rig, HasNominalModel):
        return ModelChoice(rig.nominal_model(channel), f"nominal:{rig.info.backend}")
    return ModelChoice(ThermalModel.paper(), "paper")


class BundleHold:
    """A bundle held for one run (its run lock in the sessions folder); ``release`` lets it go, once, from any
    thread; also a context manager. A second run of the bundle in that folder, from either front end, is refused
    while it is held."""

    def __init__(self, bundle_id: str, held) -> None:
        self.bundle_id = bundle_id
        self._held = held  # the registry's entered context manager; None once released
        self._mutex = threading.Lock()

    @property
    def held(self) -> bool:
        return self._held is not None

    def release(self) -> None:
        with self._mutex:
            held, self._held = self._held, None
        if held is not None:
            held.__exit__(None, None, None)

    def __enter__(self) -> BundleHold:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def hold_bundle(registry: BundleRegistry, bundle_id: str) -> BundleHold:
    """Take the bundle's run lock now (one trial per bundle and sessions folder): ``BenchError`` with one line
    when another run (the CLI's, the TUI's, a calibration) holds it. Take it before anything is opened or heated
    and keep it until the bundle's state and outcome are stored."""
    held = registry.bundle_in_use(bundle_id)
    try:
        held.__enter__()
    except SessionError as exc:
        raise BenchError(str(exc)) from None
    return BundleHold(bundle_id, held)


def restore_bundle(rig: Rig, record: BundleRecord | None) -> None:
    """A rig opened for this bundle (``open_rig(bundle=...)``) continues from the fatigue it had last time."""
    if record is not None and record.sim_state and isinstance(rig, SimulatedBundle):
        rig.restore_bundle_state(record.sim_state)


def bundle_state(rig: Rig) -> list[dict] | None:
    """The simulated wires' fatigue now (None on a real rig), for the registry."""
    return rig.export_bundle_state() if isinstance(rig, SimulatedBundle) else None


@contextmanager
def bundle_on_rig(rig: Rig, registry: BundleRegistry, bundle_id: str | None) -> Iterator[None]:
    """A rig that stays open between bundles (the TUI's): swap the bundle's simulated wires in for one
    procedure and keep their aging in the registry afterwards. A real rig is left alone."""
    if not isinstance(rig, SimulatedBundle) or not bundle_id:
        yield
        return
    record = registry.get(bundle_id)
    rig.swap_bundle(bundle_id, record.sim_state if record else None)
    try:
        yield
    finally:
        keep_aging(rig, registry, bundle_id)


def keep_aging(rig: SimulatedBundle, registry: BundleRegistry, bundle_id: str) -> None:
    """The simulated wires' fatigue now, kept in the bundle's registered record (no session is recorded)."""
    state = rig.export_bundle_state()

    def keep(record):  # under the registry lock: a concurrent writer's changes are kept
        if record is not None:
            record.sim_state = state
        return record

    registry.update(bundle_id, keep)


@contextmanager
def lift_load(rig: Rig) -> Iterator[None]:
    """The limb laid on its side with the 50 g load for one lift (simulated rig), the blocked test after."""
    if not isinstance(rig, HasSimulatedTip) or rig.lift is not None:
        yield
        return
    from ..rig.plant import LiftLoad, LiftParams

    rig.lift = LiftLoad(LiftParams())  # free motion, no force plate
    try:
        yield
    finally:
        rig.lift = None


def record_outcome(
    registry: BundleRegistry,
    bundle_id: str,
    session_path: Path,
    cycles: int,
    t_set_c: float | None,
    protocol: str,
    rig: Rig | None = None,
) -> str:
    """Add a finished session to the bundle's history (with its simulated aging when ``rig`` is given).

    Returns '' or a one-line warning: the session file is safe whatever happens to the registry.
    """
    try:
        registry.record_session(
            bundle_id, session_path, cycles, t_set_c, protocol, sim_state=bundle_state(rig) if rig is not None else None
        )
    except (SessionError, OSError) as exc:
        return f"bundle registry not updated: {exc}"
    return ""


def accept_calibration(
    registry: BundleRegistry,
    bundle_id: str,
    fit: CalibrationResult,
    session_path: Path | None,
    channel: int,
    now: datetime | None = None,
) -> BundleRecord:
    """Store an accepted fit as the bundle's model (the supervisor uses it from now on).

    Raises CalibrationError when the fit failed a plausibility check (``fit.refusal()`` says why and what to record
    instead), SessionError when the bundle is not registered.
    """
    if not fit.accepted:
        raise CalibrationError(fit.refusal())

    def accept(record):  # read-modify-write under the registry lock
        if record is None:
            raise SessionError(f"bundle '{bundle_id}' is not registered: register it to keep its calibration")
        record.model = {
            **fit.model.to_dict(),
            **fit.to_json(),
            "session": str(session_path),
            "channel": channel,
            "accepted_at": (now or datetime.now()).isoformat(timespec="seconds"),
        }
        if record.state in ("registered", "checked"):
            record.state = "calibrated"
        return record

    accepted = registry.update(bundle_id, accept)
    assert accepted is not None  # accept returns the record or raises
    return accepted
