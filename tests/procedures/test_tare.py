"""Taring the load cell (procedures/tare.py): the zero set with the limb unloaded, refused when it cannot be."""

from __future__ import annotations

import pytest

from smatui.core.clock import VirtualClock
from smatui.procedures.checks import check_load_cell
from smatui.procedures.tare import SHIFT_WARN_N, TareError, tare_load_cell
from smatui.rig.base import RigInfo, Sample
from smatui.rig.capabilities import Tares
from smatui.rig.emulated import EmulatedRig
from smatui.rig.plant import PlantParams
from smatui.rig.serial_rig import SerialRig
from smatui.rig.sim import Fault, SimulatedRig


def test_every_rig_can_tare_behind_the_protocol():
    assert isinstance(SimulatedRig(VirtualClock()), Tares)
    assert isinstance(SerialRig.__new__(SerialRig), Tares) and isinstance(EmulatedRig.__new__(EmulatedRig), Tares)


def test_a_drifted_zero_is_tared_away_and_the_checklist_s_load_cell_check_then_passes():
    clock = VirtualClock()
    rig = SimulatedRig(clock=clock, load_offset_n=0.3)
    assert not check_load_cell(rig, clock).ok  # reads +0.3 N: "tare the load cell"
    res = tare_load_cell(rig)
    assert res.offset_unit == "N" and res.offset == pytest.approx(0.3, abs=0.01)
    assert res.zero_shift_n == pytest.approx(0.3, abs=0.02) and abs(res.residual_n) < 0.02
    assert 0.0 < res.noise_sd_n < 0.05 and res.samples == 32 and res.warning is None
    assert "tared" in res.line() and res.to_json()["offset_unit"] == "N"
    assert check_load_cell(rig, clock).ok  # the rig keeps the tare
    assert rig.applied_duties == (0.0,) * rig.info.n_channels


def test_a_zero_that_moved_far_is_tared_with_a_warning():
    res = tare_load_cell(SimulatedRig(VirtualClock(), load_offset_n=SHIFT_WARN_N + 0.3))
    assert res.warning and "unload" in res.warning and abs(res.residual_n) < 0.02


def test_a_warm_wire_is_refused_and_nothing_changes():
    clock = VirtualClock()
    rig = SimulatedRig(clock=clock, load_offset_n=0.3)
    for _ in range(30):  # heat wire 0 well above 45 degC
        rig.set_duties([0.6, 0.0, 0.0, 0.0])
        clock.advance(0.2)
        rig.read_sample()
    with pytest.raises(TareError, match="cool below 45"):
        tare_load_cell(rig)
    assert rig.tare_n == 0.0 and rig.applied_duties == (0.0,) * 4  # heaters off on the way out


def test_no_load_cell_reading_is_one_line_that_says_what_to_do():
    rig = SimulatedRig(VirtualClock(), faults=[Fault("load_cell_stuck")])
    with pytest.raises(TareError, match="no reading.*check the HX711 cable") as exc:
        tare_load_cell(rig)
    assert "\n" not in str(exc.value) and rig.tare_n == 0.0


def test_a_wandering_force_is_refused():
    rig = SimulatedRig(VirtualClock(), params=PlantParams(force_noise_n=0.3))
    with pytest.raises(TareError, match="wanders.*nothing touches the limb"):
        tare_load_cell(rig)


def test_a_rig_without_a_tare_is_refused():
    class NoTare:
        info = RigInfo("other", 1)

        def read_sample(self):
            return Sample(0.0, (24.0,), 0.0, (0,))

        def set_duties(self, duties):
            pass

        def all_off(self):
            pass

        def close(self):
            pass

    with pytest.raises(TareError, match="cannot set a load-cell zero"):
        tare_load_cell(NoTare())
