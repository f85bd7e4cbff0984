"""Optional rig and clock features are protocols, and the code asks them instead of probing attributes."""

import re
from pathlib import Path

from smatui.core.clock import AdvancesTime, HasSpeed, RealClock, ScaledClock, VirtualClock
from smatui.rig.capabilities import (
    ClearsFaults,
    HasLinkStats,
    HasNominalModel,
    HasSimulatedTip,
    HasTrueTemperature,
    Reconnects,
    ReportsAppliedDuties,
    SimulatedBundle,
    applied_duties,
)
from smatui.rig.emulated import EmulatedRig
from smatui.rig.serial_rig import SerialRig
from smatui.rig.sim import SimulatedRig

SMATUI = Path(__file__).resolve().parents[2] / "smatui"


def test_the_simulated_rig_has_the_simulation_capabilities():
    rig = SimulatedRig(VirtualClock())
    # Reconnects: after an injected board reset it needs one, like the board.
    for cap in (
        HasNominalModel,
        SimulatedBundle,
        ClearsFaults,
        ReportsAppliedDuties,
        HasSimulatedTip,
        Reconnects,
        HasTrueTemperature,
    ):
        assert isinstance(rig, cap), cap.__name__
    assert not isinstance(rig, HasLinkStats)
    assert applied_duties(rig) == (0.0,) * rig.info.n_channels


def test_the_serial_rig_has_the_link_capabilities_only():
    rig = SerialRig.__new__(SerialRig)  # no port opened: the capabilities are the class's methods
    for cap in (HasLinkStats, ClearsFaults, Reconnects):
        assert isinstance(rig, cap), cap.__name__
    for cap in (HasNominalModel, SimulatedBundle, HasSimulatedTip, ReportsAppliedDuties, HasTrueTemperature):
        assert not isinstance(rig, cap), cap.__name__
    assert applied_duties(rig) is None
    # The emulated board is a serial rig whose "plant" is the emulator's model: it knows the true temperature.
    assert isinstance(EmulatedRig.__new__(EmulatedRig), HasTrueTemperature)


def test_clock_capabilities():
    assert isinstance(VirtualClock(), AdvancesTime) and not isinstance(VirtualClock(), HasSpeed)
    assert isinstance(ScaledClock(4.0), HasSpeed) and isinstance(RealClock(), HasSpeed)
    assert not isinstance(RealClock(), AdvancesTime)


def test_no_attribute_probing_of_rig_or_clock_features():
    probe = re.compile(r"(getattr|hasattr)\([^,()]*\b(rig|clock)\b")
    found = [
        f"{p.relative_to(SMATUI)}:{i}: {line.strip()}"
        for p in SMATUI.rglob("*.py")
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if probe.search(line)
    ]
    assert not found, "use the protocols of smatui/rig/capabilities.py:\n" + "\n".join(found)
