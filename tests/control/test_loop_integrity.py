"""The loop when the record cannot be kept or the inputs would switch protection off (issue 11)."""

import dataclasses
import math
import subprocess

import pytest

from smatui.control.generators import C2Generator, C2Params
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import VirtualClock
from smatui.rig.base import RigError
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig
from smatui.store.session import SessionWriter, read_session


class WatchedRig:
    """A simulated rig that remembers the highest duty commanded after a given moment."""

    def __init__(self, rig):
        self.rig = rig
        self.after_off = None  # duties commanded after the last all_off

    info = property(lambda self: self.rig.info)

    def read_sample(self):
        return self.rig.read_sample()

    def set_duties(self, duties):
        if self.after_off is not None:
            self.after_off.append(max(duties))
        self.rig.set_duties(duties)

    def all_off(self):
        self.after_off = []
        self.rig.all_off()

    def close(self):
        self.rig.close()

    @property
    def applied_duties(self):
        return self.rig.applied_duties


def make_loop(rig, clock, writer, cycles=30):
    gen = C2Generator(140.0, cycles, C2Params(heat_s=10.0, cool_s=10.0))
    return ControlLoop(rig, clock, gen, Supervisor(SIM_NOMINAL_MODEL, 140.0), LoopConfig(t_set_c=140.0), writer=writer)


class FailAfter:
    """Wraps the writer's samples dataset: its flush fails like a full disk after ``n`` good flushes."""

    def __init__(self, ds, n):
        self._ds, self.n = ds, n

    def __getattr__(self, name):
        return getattr(self._ds, name)

    def __setitem__(self, key, value):
        self._ds[key] = value

    def flush(self):
        self.n -= 1
        if self.n < 0:
            raise RuntimeError(
                "Unable to flush dataset (file write failed: errno = 28, error message = 'No space left on device')"
            )
        self._ds.flush()


def test_a_write_failure_ends_the_run_as_a_fault_with_heaters_off(tmp_path):
    clock = VirtualClock()
    rig = WatchedRig(SimulatedRig(clock))
    writer = SessionWriter(tmp_path / "s.h5", n_channels=rig.info.n_channels, metadata={"protocol": "fatigue"})
    writer._datasets["samples"] = FailAfter(writer._datasets["samples"], 3)
    res = make_loop(rig, clock, writer, cycles=200).run()  # 200 cycles are ~20,000 rows, ~10 block flushes
    assert res.status == "fault" and "disk is full" in res.reason
    assert res.cycles_completed < 100  # it stopped at once instead of running on without a record
    assert rig.after_off == [] and max(rig.applied_duties) == 0.0
    assert any(kind == "disk_full" for _, kind, _ in res.events)
    s = read_session(tmp_path / "s.h5")
    assert s.status == "fault" and s.zero_rows_from is None
    assert len(s.samples) == writer.samples_written > 0


@pytest.fixture
def tiny_disk(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_real_full_disk_ends_the_run_and_the_file_never_says_completed(tiny_disk):
    clock = VirtualClock()
    rig = WatchedRig(SimulatedRig(clock))
    writer = SessionWriter(tiny_disk / "s.h5", n_channels=rig.info.n_channels, metadata={"protocol": "fatigue"})
    res = make_loop(rig, clock, writer, cycles=400).run()
    assert res.status == "fault" and "disk is full" in res.reason
    assert max(rig.applied_duties) == 0.0
    s = read_session(tiny_disk / "s.h5")
    assert s.status != "completed" and s.zero_rows_from is None and len(s.samples) > 0


@pytest.mark.parametrize("limit", [math.nan, math.inf, 1000.0])
def test_a_hard_limit_that_would_switch_the_guard_off_is_refused(limit):
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    gen = C2Generator(140.0, 1)
    with pytest.raises(RigError, match="hard limit"):
        ControlLoop(
            rig, clock, gen, Supervisor(SIM_NOMINAL_MODEL, 140.0), LoopConfig(t_set_c=140.0, hard_limit_c=limit)
        )


def test_samples_of_another_width_end_the_run_as_a_lost_link(tmp_path):
    clock = VirtualClock()
    sim = SimulatedRig(clock)

    class Shrinking(WatchedRig):
        calls = 0

        def read_sample(self):
            self.calls += 1
            s = self.rig.read_sample()
            if self.calls > 20:
                s = dataclasses.replace(s, temps_c=s.temps_c[:2], channel_status=s.channel_status[:2])
            return s

    rig = Shrinking(sim)
    writer = SessionWriter(tmp_path / "w.h5", n_channels=rig.info.n_channels, metadata={})
    res = make_loop(rig, clock, writer).run()
    assert res.status == "fault" and "link lost" in res.reason and "channels" in res.reason
    assert read_session(tmp_path / "w.h5").status == "fault"
