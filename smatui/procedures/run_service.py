"""The run service: starting a fatigue trial, a resumed trial or the validation lift, for both front ends.

A front end builds a ``TrialSpec`` from its form or its flags, then:

1. ``prepare_run(spec, registry, rig_kind=..., rig=...)`` validates the spec (once) and returns a ``RunPlan``:
   the questions to ask before heating, as data. ``plan.refusal`` is the interlock's refusal (the real rig heats
   only a checked bundle; ``plan.allow(override)`` answers it with who and why), ``plan.interlock_warning`` the
   interlock's warning, ``plan.reuse_warning`` a bundle that already ran, ``plan.warnings`` what both front ends
   say before heating (that and ``plan.notes``, one wording), ``plan.extrapolation`` a model used above its
   calibration, ``plan.summary`` what will heat. Without a rig yet (the command line decides the interlock
   before it opens a port) ``plan.on_rig(rig)`` chooses the model once the rig is open.
2. ``RunSession(plan, registry, rig, clock, path, hold=...)`` owns the rest: the bundle's run lock (``hold``,
   released by ``close``), the model choice, the session's options, the listener wiring and the one
   bundle-aging lifecycle of a simulated bundle (``BundleSession``, which a calibration uses too): ``start``
   puts the bundle's wires on the rig with the fatigue they had, ``finish`` records the outcome in the registry
   with the same rig (its aging with it); on the TUI's shared rig a run that raised keeps its aging all the
   same. ``run(listener)`` does it around the procedure.

A campaign's trial (``campaign.runner.run_job``) is a ``RunSession`` as well, asked with ``what='a campaign
trial'`` and the front end's override. A calibration asks ``prepare_heating`` and runs in a ``BundleSession``
(``record_calibration``); a fault drill asks ``prepare_drill`` (the checks before the checklist's drills) and
keeps its outcome with ``record_check``.

Nothing here prints or asks: the front ends show the plan's questions and the outcome.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..control.listener import RunListener
from ..control.planning import planned_cycle_s
from ..control.records import RunResult
from ..core.clock import Clock
from ..rig.base import Rig
from ..rig.capabilities import SimulatedBundle
from ..store.bundles import BundleRecord, BundleRegistry
from ..store.session import SessionError
from . import bench
from .bench import BundleHold, ModelChoice
from .fatigue import TrialOptions, TrialSpec, expected_duration_s, run_trial
from .interlocks import InterlockError, Override, drill_checks_state, heating_interlock, heating_summary

if TYPE_CHECKING:
    from ..analysis.stopping import StopRule
    from .lift import LiftOptions, LiftOutcome
    from .resume import ResumePoint


def what_heats(protocol: str) -> str:
    """The interlock's and the summary's name for a run of ``protocol``."""
    return "the lift" if protocol == "lift" else "a fatigue run"


def ask_interlock(
    record: BundleRecord | None,
    bundle_id: str,
    rig_kind: str,
    what: str,
    override: Override | None = None,
    checks: tuple[bool, str] | None = None,
) -> tuple[str | None, str | None, dict | None]:
    """The interlock's answer as data: (refusal or None, warning or None, the override's record or None);
    ``checks``: the (passed, missing) that applies when not the bundle's whole checklist (a drill's)."""
    try:
        warning, stored = heating_interlock(record, bundle_id, rig_kind, what, override, checks)
    except InterlockError as refusal:
        return str(refusal), None, None
    return None, warning, stored


@dataclass
class RunPlan:
    """A run's questions before heating, answered by the front end. ``refusal`` set: ask for an override."""

    spec: TrialSpec
    record: BundleRecord | None
    rig_kind: str
    refusal: str | None = None  # the interlock refused: heat only with an override (``allow``)
    interlock_warning: str | None = None  # the interlock allowed, with this said before heating
    override: dict | None = None  # the override's record, stored in the session
    reuse_warning: str = ""  # the bundle has run before: said by both (``warnings``), the TUI asks "run it anyway?"
    notes: list[str] = field(default_factory=list)  # more to say before heating (``warnings``)
    choice: ModelChoice | None = None  # the model (``on_rig``)
    extrapolation: str = ""  # the model is used above the hottest temperature its calibration saw
    resume: ResumePoint | None = None  # a resumed trial: the dead session it goes on from
    heats: str = ""  # what heats, in the interlock's words ('' : ``what_heats(protocol)``; 'a campaign trial')

    @property
    def what(self) -> str:
        return self.heats or what_heats(self.spec.protocol)

    @property
    def warnings(self) -> list[str]:
        """What both front ends say before heating, in one wording (the CLI's ``smatui: warning:`` lines, the
        TUI's bundle line as sentences): a bundle that ran before, then the notes."""
        return [w for w in (self.reuse_warning, *self.notes) if w]

    @property
    def session_metadata(self) -> dict:
        """What the interlock adds to the session (an override: who and why)."""
        return {"override": self.override} if self.override else {}

    def allow(self, override: Override) -> RunPlan:
        """The interlock asked again with the technician's override; InterlockError when it still refuses."""
        warning, stored = heating_interlock(self.record, self.spec.bundle, self.rig_kind, self.what, override)
        return dataclasses.replace(self, refusal=None, interlock_warning=warning, override=stored)

    def reread(self, registry: BundleRegistry) -> RunPlan:
        """The plan with the bundle's record as it is now (read again once its run lock is held: a run that
        ended meanwhile aged the wires, a calibration stored a model); the model is chosen again (``on_rig``)."""
        return dataclasses.replace(self, record=registry.get(self.spec.bundle), choice=None, extrapolation="")

    def on_rig(self, rig: Rig, *, model_file: str | None = None, strict: bool = True) -> RunPlan:
        """The plan on an open rig: the channel checked against it and the model chosen (``bench.choose_model``;
        BenchError when ``strict`` and the chosen model is unusable)."""
        self.spec.check_channel(rig.info.n_channels)
        choice = bench.choose_model(rig, self.record, channel=self.spec.channel, model_file=model_file, strict=strict)
        return dataclasses.replace(self, choice=choice, extrapolation=extrapolation(choice, self.spec.t_set_c))

    @property
    def per_cycle_s(self) -> float:
        """The plan's cycle length with the chosen model (the progress estimate)."""
        spec = self.spec
        return planned_cycle_s(spec.controller, spec.t_set_c, self._model, **spec.generator_params)

    @property
    def _model(self):
        if self.choice is None:
            raise ValueError("the plan has no model yet: call on_rig first")
        return self.choice.model

    def summary(self, expected_s: float | None = None) -> str:
        """The paragraph said before heating; ``expected_s`` defaults to the generator's own estimate."""
        spec = self.spec
        return heating_summary(
            bundle=spec.bundle,
            controller=spec.controller,
            t_set_c=spec.t_set_c,
            cycles=spec.cycles,
            expected_s=expected_duration_s(spec) if expected_s is None else expected_s,
            model_source=self.choice.source if self.choice is not None else "?",
            rig_kind=self.rig_kind,
        )


def extrapolation(choice: ModelChoice, t_set_c: float) -> str:
    """'' or why the model is extrapolated at ``t_set_c`` (above the hottest temperature its calibration saw)."""
    if (choice.doc or {}).get("t_max_seen_c") is None:
        return ""  # no calibrated range to compare with (nominal or paper model): spare the scipy import
    from ..control.calibration import extrapolation_warning

    return extrapolation_warning(choice.doc, t_set_c) or ""


def reuse_warning(spec: TrialSpec, record: BundleRecord | None) -> str:
    """A fatigue trial uses a fresh bundle, a lift a bundle not lifted before: '' or what to confirm."""
    if record is None:
        return ""
    if spec.protocol == "lift":
        if any("_lift_" in str(p) for p in record.sessions):
            return f"bundle {spec.bundle} has already been lifted: a second lift ages it further"
        return ""
    if record.cycles_done == 0:
        return ""
    return (
        f"bundle {spec.bundle} has already run {record.cycles_done} cycles ({record.state}): the method uses a "
        "fresh bundle per trial, so this run will not be comparable with a fresh one"
    )


def prepare_run(
    spec: TrialSpec,
    registry: BundleRegistry,
    *,
    rig_kind: str,
    rig: Rig | None = None,
    override: Override | None = None,
    model_file: str | None = None,
    strict: bool = True,
    resume: ResumePoint | None = None,
    what: str = "",
) -> RunPlan:
    """Validate ``spec`` (TrialError) and gather what to ask before heating. The bundle's record comes from the
    registry (SessionError: it is unreadable); with ``rig`` the model is chosen too (``RunPlan.on_rig``).
    The interlock's refusal is returned as ``plan.refusal``, never raised (``override``: one given up front;
    ``what``: the interlock's name for the run, by default the protocol's)."""
    spec.validate()
    record = registry.get(spec.bundle)
    plan = RunPlan(spec, record, rig_kind, resume=resume, heats=what)
    if resume is None:
        plan.reuse_warning = reuse_warning(spec, record)
    if spec.protocol == "lift" and (record is None or not record.sessions):
        plan.notes.append(f"bundle {spec.bundle} has no fatigue history here; the lift compares fatigued bundles")
    plan.refusal, plan.interlock_warning, plan.override = ask_interlock(
        record, spec.bundle, rig_kind, plan.what, override
    )
    if rig is not None:
        plan = plan.on_rig(rig, model_file=model_file, strict=strict)
    return plan


@dataclass
class RunOutcome:
    """What a run ended with: the loop's result, its session, the lift's tracking, the registry's word."""

    result: RunResult
    path: Path
    lift: LiftOutcome | None = None
    registry_problem: str = ""  # '' or why the registry was not updated (the session file is safe)


@dataclass
class RunExtras:
    """What a front end adds to a run beyond the plan: the end-of-test rule, the lift's camera, the session's
    own metadata (a campaign's name and trial)."""

    stop_rule: StopRule | None = None
    lift: LiftOptions | None = None
    metadata: dict = field(default_factory=dict)


class BundleSession:
    """A bundle held for one procedure on a rig: its run lock (``hold``, let go by ``close``) and its simulated
    wires' one aging lifecycle. ``shared_rig``: the rig stays open between bundles (the TUI's), so the bundle's
    wires are swapped in; otherwise it was opened for this bundle (``bench.open_rig(bundle=...)``) and only their
    fatigue is restored. ``on_rig()`` holds the wires on the rig for the procedure; ``record_outcome`` records
    its session with the rig's aging, and a procedure that ended without one keeps the aging all the same."""

    def __init__(
        self,
        registry: BundleRegistry,
        rig: Rig,
        bundle_id: str,
        *,
        record: BundleRecord | None = None,
        hold: BundleHold | None = None,
        shared_rig: bool = False,
    ) -> None:
        self.registry, self.rig, self.bundle_id, self.record = registry, rig, bundle_id, record
        self.hold = hold
        self.shared_rig = shared_rig
        self._aging_kept = False

    def close(self) -> None:
        """Let the bundle go (its run lock); safe to call more than once."""
        if self.hold is not None:
            self.hold.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """The bundle's simulated wires on the rig with the fatigue they had (a real rig is left alone)."""
        rig = self.rig
        if not isinstance(rig, SimulatedBundle):
            return
        if self.shared_rig:
            record = self.registry.get(self.bundle_id)
            rig.swap_bundle(self.bundle_id, record.sim_state if record else None)
        else:
            bench.restore_bundle(rig, self.record)

    @contextmanager
    def on_rig(self) -> Iterator[BundleSession]:
        """``start``, then the procedure; on every way out the aging is kept (once: with the recorded outcome,
        else by itself)."""
        self.start()
        try:
            yield self
        finally:
            self.keep_aging()

    def record_outcome(self, path: Path, cycles: int, t_set_c: float | None, protocol: str) -> str:
        """The finished session in the bundle's history, with the rig's simulated aging: '' or a one-line warning
        (the session file is safe whatever happens to the registry)."""
        problem = bench.record_outcome(self.registry, self.bundle_id, path, cycles, t_set_c, protocol, self.rig)
        self._aging_kept = True
        return problem

    def record_calibration(self, path: Path) -> str:
        """A calibration run that finished (its fit stored in the session) in the bundle's history, with the rig's
        aging, as ``record_outcome``; a bundle that is not registered gets no record (its run stays a session
        file). Both front ends call it."""
        try:
            registered = self.registry.get(self.bundle_id) is not None
        except SessionError as exc:
            return f"bundle registry not updated: {exc}"
        return self.record_outcome(path, 0, None, "calibration") if registered else ""

    def keep_aging(self) -> None:
        """A procedure that recorded no outcome: its simulated wires' aging is kept all the same."""
        if self._aging_kept or not self.shared_rig or not isinstance(self.rig, SimulatedBundle):
            return  # a rig opened for one run is closed with it; the registry keeps the aging of recorded runs
        bench.keep_aging(self.rig, self.registry, self.bundle_id)
        self._aging_kept = True


class RunSession(BundleSession):
    """One run of a plan on an open rig (see the module's docstring)."""

    def __init__(
        self,
        plan: RunPlan,
        registry: BundleRegistry,
        rig: Rig,
        clock: Clock,
        path: Path,
        *,
        hold: BundleHold | None = None,
        shared_rig: bool = False,
        extras: RunExtras | None = None,
    ) -> None:
        if plan.choice is None:
            plan = plan.on_rig(rig, strict=not shared_rig)
        if plan.refusal is not None:
            raise InterlockError(plan.refusal)  # a front end asks for the override before it starts a run
        super().__init__(registry, rig, plan.spec.bundle, record=plan.record, hold=hold, shared_rig=shared_rig)
        self.plan, self.clock, self.path = plan, clock, Path(path)
        self.extras = extras or RunExtras()
        self.outcome: RunOutcome | None = None

    @property
    def spec(self) -> TrialSpec:
        """The trial this session runs (a resumed trial's: the cycles it has left)."""
        return self.plan.spec

    @property
    def choice(self) -> ModelChoice:
        assert self.plan.choice is not None
        return self.plan.choice

    def finish(self, result: RunResult, path: Path, lift: LiftOutcome | None = None) -> RunOutcome:
        """Record the finished session in the bundle's history, with the rig's simulated aging."""
        self.path = path
        spec = self.spec
        problem = self.record_outcome(path, result.cycles_completed, spec.t_set_c, spec.protocol)
        self.outcome = RunOutcome(result, path, lift, problem)
        return self.outcome

    def record_dead_run(self) -> str:
        """A resumed trial: the dead run never reached the registry, so its completed cycles go in now, once."""
        point = self.plan.resume
        if point is None:
            return ""
        spec = point.spec
        return bench.record_outcome(
            self.registry, spec.bundle, point.path, point.cycles_done_here, spec.t_set_c, "fatigue"
        )

    # --- the run --------------------------------------------------------------------------------------
    def options(self) -> TrialOptions:
        plan, choice = self.plan, self.choice
        return TrialOptions(
            model_source=choice.source,
            bundle_record=plan.record.to_dict() if plan.record else None,
            extra_metadata={**self.extras.metadata, **plan.session_metadata} or None,
            loop_options=choice.loop_options(),
            stop_rule=self.extras.stop_rule,
            spec_validated=True,
        )

    def run(self, listener: RunListener | None = None) -> RunOutcome:
        """Start, run the plan's procedure with ``listener`` and finish; heaters are off when this returns or
        raises (the procedures see to it). Runs in the thread that drives the rig."""
        with self.on_rig():
            result, path, lift = self._procedure(listener)
            return self.finish(result, path, lift)

    def _procedure(self, listener: RunListener | None):
        plan, model, options = self.plan, self.choice.model, self.options()
        if plan.resume is not None:
            from .resume import run_resumed_trial

            result, path = run_resumed_trial(
                plan.resume, self.rig, self.clock, model, self.path, options=options, listener=listener
            )
            return result, path, None
        if plan.spec.protocol == "lift":
            from .lift import LiftOptions, run_lift

            with bench.lift_load(self.rig):  # the limb on its side: free motion, no force plate
                result, path, lifted = run_lift(
                    plan.spec,
                    self.rig,
                    self.clock,
                    model,
                    self.path,
                    lift=self.extras.lift or LiftOptions(),
                    options=options,
                    listener=listener,
                )
            return result, path, lifted
        result, path = run_trial(plan.spec, self.rig, self.clock, model, self.path, options=options, listener=listener)
        return result, path, None


@dataclass
class HeatingPlan:
    """The questions before a calibration or a fault drill heats a bundle (a run's are a ``RunPlan``): the
    interlock's refusal or warning, and the override's record for the session."""

    bundle_id: str
    record: BundleRecord | None
    rig_kind: str
    what: str = "a calibration"
    refusal: str | None = None
    interlock_warning: str | None = None
    override: dict | None = None
    checks: tuple[bool, str] | None = None  # the checks that apply when not the whole checklist (a drill's)

    @property
    def session_metadata(self) -> dict:
        return {"override": self.override} if self.override else {}

    def allow(self, override: Override) -> HeatingPlan:
        """The interlock asked again with the technician's override; InterlockError when it still refuses."""
        warning, stored = heating_interlock(
            self.record, self.bundle_id, self.rig_kind, self.what, override, self.checks
        )
        return dataclasses.replace(self, refusal=None, interlock_warning=warning, override=stored)


def prepare_heating(
    bundle_id: str, registry: BundleRegistry, *, rig_kind: str, what: str = "a calibration", override=None
) -> HeatingPlan:
    """The bundle's record (SessionError: the registry is unreadable) and the interlock's answer, as data."""
    record = registry.get(bundle_id)
    plan = HeatingPlan(bundle_id, record, rig_kind, what)
    plan.refusal, plan.interlock_warning, plan.override = ask_interlock(record, bundle_id, rig_kind, what, override)
    return plan


def prepare_drill(
    fault: str,
    bundle_id: str,
    registry: BundleRegistry,
    *,
    rig_kind: str,
    channel: int = 0,
    override=None,
    procedure: str = "C1",
) -> HeatingPlan:
    """A fault drill's questions before heating: DrillError when the drill may not run on this rig (an unsafe
    one on the board), else the interlock's answer for the checks a drill needs (``drill_checks_state``: the
    drills are the checklist's last step), as data; SessionError: the registry is unreadable."""
    from .drills import check_drill_allowed

    check_drill_allowed(fault, rig_kind, procedure)
    record = registry.get(bundle_id)
    checks = drill_checks_state(record, bundle_id, channel)
    plan = HeatingPlan(bundle_id, record, rig_kind, "a drill", checks=checks)
    plan.refusal, plan.interlock_warning, plan.override = ask_interlock(
        record, bundle_id, rig_kind, plan.what, override, checks
    )
    return plan


def record_check(registry: BundleRegistry, bundle_id: str, check: dict) -> str:
    """A check's outcome (a drill's) kept with a registered bundle's checks, under the registry's lock: '' or a
    one-line warning (the session file is safe); an id that is not registered gets no record."""

    def add(record):
        if record is not None:
            record.checks.append(check)
        return record

    try:
        registry.update(bundle_id, add)
    except (SessionError, OSError) as exc:
        return f"bundle registry not updated: {exc}"
    return ""
