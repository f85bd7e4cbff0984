"""The run service both front ends start runs with: the questions before heating as data, then one session
that restores a simulated bundle's fatigue, runs, and records the outcome with the same rig."""

import pytest

from smatui.core.clock import VirtualClock
from smatui.procedures import bench
from smatui.procedures.fatigue import TrialError, TrialSpec
from smatui.procedures.interlocks import InterlockError, Override
from smatui.procedures.run_service import RunSession, prepare_heating, prepare_run
from smatui.rig.sim import SimulatedRig
from smatui.store.bundles import BundleRecord, BundleRegistry


def _registry(tmp_path, **kw) -> BundleRegistry:
    registry = BundleRegistry(tmp_path)
    registry.register(BundleRecord(id="B01", **kw))
    return registry


def test_the_spec_is_validated_and_the_channel_checked_on_the_rig(tmp_path):
    registry = _registry(tmp_path)
    with pytest.raises(TrialError, match="unknown controller"):
        prepare_run(TrialSpec("C9", 140.0, 3, "B01"), registry, rig_kind="sim")
    rig = SimulatedRig(VirtualClock())
    with pytest.raises(TrialError, match="channel 7 does not exist"):
        prepare_run(TrialSpec("C1", 140.0, 3, "B01", channel=7), registry, rig_kind="sim", rig=rig)


def test_the_interlock_refuses_on_the_real_rig_as_data_and_an_override_answers_it(tmp_path):
    registry = _registry(tmp_path)  # registered, never checked
    plan = prepare_run(TrialSpec("C2", 120.0, 3, "B01"), registry, rig_kind="serial")
    assert plan.refusal and "refused" in plan.refusal and plan.override is None
    allowed = plan.allow(Override("J. Smith", "checked by hand"))
    assert allowed.refusal is None and "overridden by J. Smith" in allowed.interlock_warning
    assert allowed.session_metadata["override"]["who"] == "J. Smith"
    with pytest.raises(InterlockError):  # a run is never started on a refused plan
        RunSession(plan, registry, SimulatedRig(VirtualClock()), VirtualClock(), tmp_path / "s.h5")
    on_sim = prepare_run(TrialSpec("C2", 120.0, 3, "B01"), registry, rig_kind="sim")
    assert on_sim.refusal is None and "would be refused" in on_sim.interlock_warning
    assert prepare_heating("B01", registry, rig_kind="serial").refusal


def test_the_questions_a_front_end_asks(tmp_path):
    registry = _registry(tmp_path, cycles_done=40, state="checked")
    rig = SimulatedRig(VirtualClock())
    plan = prepare_run(TrialSpec("C1", 140.0, 3, "B01"), registry, rig_kind="sim", rig=rig)
    assert "already run 40 cycles" in plan.reuse_warning
    assert plan.choice.source == "nominal:sim" and plan.extrapolation == ""
    assert plan.summary().startswith("bundle B01, generator C1, T_SET 140 degC, 3 cycles") and "nominal:sim" in (
        plan.summary()
    )
    lift = prepare_run(TrialSpec("C1", 140.0, 3, "B01", protocol="lift"), registry, rig_kind="sim", rig=rig)
    assert lift.reuse_warning == "" and "no fatigue history" in lift.notes[0]
    # One wording, said by both front ends: the CLI's warning lines, the TUI's bundle line.
    assert plan.warnings == [plan.reuse_warning] and lift.warnings == lift.notes


def _session(registry, tmp_path, name, hold=None):
    clock = VirtualClock()
    plan = prepare_run(TrialSpec("C2", 120.0, 2, "B01"), registry, rig_kind="sim")
    rig = bench.open_rig("sim", clock, bundle="B01")  # a rig opened for this bundle, as the CLI's
    return RunSession(plan.on_rig(rig), registry, rig, clock, tmp_path / name, hold=hold)


def test_one_session_records_the_aging_with_the_outcome_and_the_next_one_restores_it(tmp_path):
    registry = _registry(tmp_path)
    hold = bench.hold_bundle(registry, "B01")
    with _session(registry, tmp_path, "first.h5", hold) as first:
        outcome = first.run()
        assert hold.held  # the lock is the session's until it closes
    assert not hold.held
    assert outcome.result.cycles_completed == 2 and outcome.registry_problem == ""
    record = registry.get("B01")
    assert str(outcome.path) in record.sessions and record.cycles_done == 2
    aged = first.rig.export_bundle_state()
    assert record.sim_state == aged  # recorded with the outcome, from the same rig

    second = _session(registry, tmp_path, "second.h5")
    assert second.rig.export_bundle_state() != aged  # freshly drawn wires
    second.start()
    assert second.rig.export_bundle_state() == aged  # the bundle goes on with the fatigue it had
