"""A MOSFET stuck on another wire during a run on the emulated board (marked `emulator`, about 10 s): the loop's
UncommandedHeat rule, or the board's latch it reads, ends the run as ``uncommanded_heat``, and the board cuts the
supply."""

from __future__ import annotations

import math
import threading
import time

import pytest

from smatui.control.generators import make_generator
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import RealClock
from smatui.core.status import RunStatus
from smatui.rig.base import RigStatus
from smatui.rig.emulated import APT_PACKAGES, ensure_built, open_emulated_rig, toolchain_problem
from smatui.rig.sim import SIM_NOMINAL_MODEL

pytestmark = pytest.mark.emulator


@pytest.fixture(scope="module", autouse=True)
def built():
    problem = toolchain_problem()
    if problem:
        pytest.fail(
            f"emulator tests need the AVR toolchain and simavr ({problem} missing): apt-get install {APT_PACKAGES}"
        )
    return ensure_built()


def test_a_mosfet_stuck_on_another_wire_ends_the_run_as_uncommanded_heat():
    rig = open_emulated_rig()
    try:
        deadline = time.monotonic() + 5.0  # the board's first frames are stale: wait for its thermocouples
        while not all(math.isfinite(t) for t in rig.read_sample().temps_c) and time.monotonic() < deadline:
            time.sleep(0.05)
        loop = ControlLoop(
            rig,
            RealClock(),
            make_generator("C2", 60.0, 1),
            Supervisor(SIM_NOMINAL_MODEL, 60.0),
            LoopConfig(t_set_c=60.0, force_required=False, realtime=False, check_response=False),
        )
        stuck_at = time.monotonic() + 5.0  # past the host's and the board's 4 s settle time
        threading.Timer(5.0, rig.harness.set_mosfet_stuck, args=(2,)).start()
        res = loop.run()
        ended = time.monotonic()
        kinds = [kind for _, kind, _ in res.events]
        assert res.status == RunStatus.FAULT and "uncommanded_heat" in kinds, res.events
        assert ended - stuck_at < 3.0
        deadline = time.monotonic() + 3.0
        while rig.harness.supply_on() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not rig.harness.supply_on() and rig.read_sample().status & RigStatus.SUPPLY_OFF
    finally:
        rig.close()
