"""A run on the virtual clock pauses the garbage collector (pure computation, no deadlines): it must make no
reference cycles that pile up meanwhile, and it must give the collector back on every way out."""

import gc

import pytest

from smatui.control.generators import C2Generator
from smatui.control.loop import ControlLoop
from smatui.control.supervisor import Supervisor
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig


def _trial(tmp_path, cycles: int, name: str) -> None:
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=3)
    res, _ = run_trial(TrialSpec("C2", 140.0, cycles, "GC"), rig, clock, rig.nominal_model(), tmp_path / f"{name}.h5")
    assert res.cycles_completed == cycles


def test_a_virtual_run_leaves_no_cyclic_garbage_that_grows_with_its_length(tmp_path):
    gc.collect()
    _trial(tmp_path, 1, "warm")  # first imports and caches
    gc.collect()
    _trial(tmp_path, 2, "short")
    short = gc.collect()
    _trial(tmp_path, 12, "long")  # six times the periods
    long = gc.collect()
    assert gc.isenabled()
    assert long <= short + 50, (short, long)


def test_the_collector_is_back_after_a_run_that_raises(tmp_path):
    class Broken(SimulatedRig):
        def read_sample(self):
            if self.clock.now() > 5.0:
                raise RuntimeError("bench PC fault")
            return super().read_sample()

    clock = VirtualClock()
    rig = Broken(clock, seed=0)
    loop = ControlLoop(rig, clock, C2Generator(140.0, 2), Supervisor(SIM_NOMINAL_MODEL, 140.0))
    assert gc.isenabled()
    with pytest.raises(RuntimeError):
        loop.run()
    assert gc.isenabled()
    assert rig.applied_duties == (0.0, 0.0, 0.0, 0.0)


def test_a_collector_switched_off_by_the_caller_stays_off(tmp_path):
    gc.disable()
    try:
        clock = VirtualClock()
        rig = SimulatedRig(clock, seed=0)
        ControlLoop(rig, clock, C2Generator(140.0, 1), Supervisor(SIM_NOMINAL_MODEL, 140.0)).run()
        assert not gc.isenabled()
    finally:
        gc.enable()
