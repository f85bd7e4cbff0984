"""--stop-when-settled on the simulated rig: the run ends completed at a cycle end, F_inf agrees with 100 cycles."""

from smatui.analysis.fits import fit_decay
from smatui.analysis.sessions import trial_record
from smatui.analysis.stopping import StopRule
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialOptions, TrialSpec, run_trial
from smatui.rig.sim import SimulatedRig
from smatui.store.session import read_session


def _run(tmp_path, name, stop_rule):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=1, bundle_key="C2-190")
    return run_trial(
        TrialSpec("C2", 190.0, 100, "B1", seed=1),
        rig,
        clock,
        rig.nominal_model(),
        tmp_path / name,
        options=TrialOptions(stop_rule=stop_rule),
    )


def test_a_settled_trial_stops_early_and_agrees_with_the_full_one(tmp_path):
    res, path = _run(tmp_path, "stopped.h5", StopRule())
    assert res.status == "completed" and 50 <= res.cycles_completed < 100
    settled = [e for e in res.events if e[1] == "settled"]
    assert len(settled) == 1 and f"after {res.cycles_completed} cycles" in settled[0][2]
    s = read_session(path)
    assert [e["kind"] for e in s.events].count("settled") == 1
    assert s.meta("stop_rule")["min_cycles"] == 50
    assert int(s.samples["cycle"].max()) == res.cycles_completed  # no heat pulse of a next cycle
    rec = trial_record(s)
    stopped = fit_decay(rec.cycles, rec.f_max_n)

    full_res, full_path = _run(tmp_path, "full.h5", None)
    assert full_res.cycles_completed == 100 and not [e for e in full_res.events if e[1] == "settled"]
    full_rec = trial_record(read_session(full_path))
    full = fit_decay(full_rec.cycles, full_rec.f_max_n)
    assert stopped.f_inf_ci_n[0] <= full.f_inf_n <= stopped.f_inf_ci_n[1]
