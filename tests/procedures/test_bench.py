"""The bench service both front ends use: clock, rig, model choice, bundle state, calibration, outcomes."""

import json
from dataclasses import replace

import pytest

from smatui.control.calibration import (
    CalibrationResult,
    calibrate,
    plausibility_checks,
    random_pwm_duties,
    synthetic_run,
)
from smatui.core.clock import RealClock, ScaledClock, VirtualClock
from smatui.core.errors import CalibrationError, SmatuiError
from smatui.core.model import ThermalModel
from smatui.procedures import bench
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig
from smatui.store.bundles import BundleRecord, BundleRegistry
from smatui.store.session import SessionError


def test_make_clock():
    assert isinstance(bench.make_clock("sim", None), VirtualClock)
    assert isinstance(bench.make_clock("sim", "max"), VirtualClock)
    assert bench.make_clock("sim", 4.0).speed == 4.0
    assert isinstance(bench.make_clock("serial", None), RealClock)
    with pytest.raises(bench.BenchError, match="only applies to the simulated rig"):
        bench.make_clock("emulated", 10.0)
    assert issubclass(bench.BenchError, SmatuiError)


def test_open_rig_draws_the_bundle_and_hangs_the_lift_load():
    clock = VirtualClock()
    rig = bench.open_rig("sim", clock, bundle="B07", lift=True)
    assert rig.info.details["bundle_key"] == "B07" and rig.lift is not None
    with pytest.raises(bench.BenchError, match="unknown rig"):
        bench.open_rig("telepathy", clock)


def _record(**kw):
    return BundleRecord(id="B01", **kw)


def test_choose_model_says_where_it_came_from(tmp_path):
    rig = SimulatedRig(VirtualClock())
    assert bench.choose_model(rig, None).source == "nominal:sim"
    assert bench.choose_model(rig, None).model == SIM_NOMINAL_MODEL
    stored = ThermalModel.paper().to_dict()
    choice = bench.choose_model(rig, _record(model=stored))
    assert (choice.source, choice.kind, choice.model) == ("bundle:B01", "bundle", ThermalModel.paper())
    path = tmp_path / "m.json"
    path.write_text(json.dumps(SIM_NOMINAL_MODEL.to_dict()))
    assert bench.choose_model(rig, _record(model=stored), model_file=str(path)).source == f"file:{path}"
    with pytest.raises(bench.BenchError, match="cannot use model file"):
        bench.choose_model(rig, None, model_file=str(tmp_path / "missing.json"))


def test_choose_model_carries_the_models_json_and_refuses_a_refused_file(tmp_path):
    rig = SimulatedRig(VirtualClock())
    doc = {**ThermalModel.paper().to_dict(), "t_max_seen_c": 110.0, "accepted": True}
    assert bench.choose_model(rig, _record(model=doc)).doc["t_max_seen_c"] == 110.0
    assert bench.choose_model(rig, None).doc is None  # the nominal model has no calibration record
    path = tmp_path / "refused.json"
    path.write_text(
        json.dumps(
            {**doc, "accepted": False, "checks": [{"name": "ambient", "ok": False, "detail": "fitted T_amb 93 degC"}]}
        )
    )
    with pytest.raises(bench.BenchError, match="refused calibration .fitted T_amb 93 degC"):
        bench.choose_model(rig, None, model_file=str(path))


def test_an_unusable_stored_model_is_refused_or_replaced_by_the_paper():
    rig = SimulatedRig(VirtualClock())
    bad = _record(model={"a1": 1.5, "a2": 1.0, "a3": 0.0, "dt_s": 0.2})  # unstable
    with pytest.raises(bench.BenchError, match="recalibrate it"):
        bench.choose_model(rig, bad)
    soft = bench.choose_model(rig, bad, strict=False)
    assert soft.source == "paper" and "unusable" in soft.problem


def test_a_rig_without_a_nominal_model_falls_back_to_the_paper():
    class Plain:
        info = SimulatedRig(VirtualClock()).info

    assert bench.choose_model(Plain(), None).source == "paper"


def test_restore_and_export_a_bundles_simulated_fatigue():
    clock = VirtualClock()
    state = bench.bundle_state(SimulatedRig(clock, bundle_key="B01"))
    state[0] = {**state[0], "health": 0.5, "cycles_seen": 400}  # as after a long session
    fresh = bench.open_rig("sim", clock, bundle="B01")
    assert bench.bundle_state(fresh) != state
    bench.restore_bundle(fresh, _record(sim_state=state))
    assert bench.bundle_state(fresh) == state


def test_bundle_on_rig_keeps_the_aging_in_the_registry(tmp_path):
    registry = BundleRegistry(tmp_path)
    registry.register(BundleRecord(id="B02"))
    rig = SimulatedRig(VirtualClock())
    with bench.bundle_on_rig(rig, registry, "B02"):
        assert rig.info.details["bundle_key"] == "B02"
    assert registry.get("B02").sim_state == rig.export_bundle_state()


def test_record_outcome_is_guarded(tmp_path, monkeypatch):
    registry = BundleRegistry(tmp_path)
    rig = SimulatedRig(VirtualClock())
    assert bench.record_outcome(registry, "B03", tmp_path / "s.h5", 3, 140.0, "fatigue", rig) == ""
    assert registry.get("B03").sim_state == rig.export_bundle_state()

    def broken(*a, **k):
        raise SessionError("disk full")

    monkeypatch.setattr(BundleRegistry, "record_session", broken)
    assert (
        bench.record_outcome(registry, "B03", tmp_path / "s.h5", 3, 140.0, "lift", rig)
        == "bundle registry not updated: disk full"
    )


def _fit(room_temp_c=None):
    """A checked fit of planted data (the paper's model); a room far from its T_amb makes it refused."""
    duty = random_pwm_duties(1500, duty_max=0.5, seed=2)
    fit = calibrate(synthetic_run(ThermalModel.paper(), duty, 0.3, seed=3), duty)
    return replace(fit, checks=tuple(plausibility_checks(fit, room_temp_c=room_temp_c)))


def test_accept_calibration_checks_plausibility_and_stores_the_channel(tmp_path):
    registry = BundleRegistry(tmp_path)
    registry.register(BundleRecord(id="B04"))
    with pytest.raises(CalibrationError, match="calibration refused: fitted T_amb 3[45].* vs room 80.0 degC"):
        bench.accept_calibration(registry, "B04", _fit(room_temp_c=80.0), tmp_path / "c.h5", 2)
    unchecked = CalibrationResult(
        model=SIM_NOMINAL_MODEL,
        method="output_error",
        one_step_rmse_c=0.1,
        free_run_rmse_c=1.0,
        samples=900,
        train_samples=600,
        test_samples=300,
    )
    with pytest.raises(CalibrationError, match="not checked"):
        bench.accept_calibration(registry, "B04", unchecked, tmp_path / "c.h5", 2)
    assert registry.get("B04").model is None
    rec = bench.accept_calibration(registry, "B04", _fit(), tmp_path / "c.h5", 2)
    assert rec.state == "calibrated" and registry.get("B04").model["channel"] == 2
    with pytest.raises(SessionError, match="not registered"):
        bench.accept_calibration(registry, "nobody", _fit(), tmp_path / "c.h5", 0)


def test_advance_idle_moves_only_a_virtual_clock():
    clock = VirtualClock()
    bench.advance_idle(clock, 0.5)
    assert clock.now() == 0.5
    scaled = ScaledClock(2.0)
    bench.advance_idle(scaled, 100.0)  # a wall clock runs by itself: nothing to do, no error
    assert scaled.now() < 100.0
