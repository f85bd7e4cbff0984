"""The real firmware in simavr, driven through the serial backend (marked `emulator`; .ci/run installs the toolchain).

Each test starts its own harness in real time, so they take a second or three each. Timing assertions use the
emulator's own clock (trace timestamps, MCU milliseconds), never the wall clock.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from smatui.rig.base import ChannelStatus, Rig, RigError, RigStatus
from smatui.rig.emulated import APT_PACKAGES, EmulatedRig, Harness, ensure_built, open_emulated_rig, toolchain_problem
from smatui.rig.factory import open_rig
from smatui.rig.serial_rig import SerialRig

pytestmark = pytest.mark.emulator
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", autouse=True)
def built():
    problem = toolchain_problem()
    if problem:
        pytest.fail(
            f"emulator tests need the AVR toolchain and simavr ({problem} missing): apt-get install {APT_PACKAGES}"
        )
    return ensure_built()


# The waits return as soon as their condition holds; their bound is wall-clock time, generous for an emulator
# that a loaded machine slows below real time (the firmware's own timing is checked in emulated time).
def wait_until(cond, timeout_s=15.0, every_s=0.02):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(every_s)
    return cond()


def heat_until(rig, duties, cond, timeout_s=15.0):
    """Keep asking for `duties` (as the control loop would, every 100 ms) until cond(sample) holds."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rig.set_duties(duties)
        s = rig.read_sample()
        if cond(s):
            return s
        time.sleep(0.05)
    raise AssertionError(f"condition not reached; last sample {s}")


def read_trace(path):
    events = []
    for line in Path(path).read_text().splitlines():
        t, *rest = line.split()
        events.append((float(t), rest))
    return events


def test_handshake_and_info(tmp_path):
    rig = open_rig("emulated", trace=tmp_path / "trace.txt")
    try:
        assert isinstance(rig, Rig) and isinstance(rig, EmulatedRig)
        info = rig.info
        assert info.backend == "emulated" and info.n_channels == 4
        assert info.firmware_version == "smatui-fw 0.3.0"
        assert info.details["protocol_version"] == 3
        assert info.details["thermocouple_chips"] == ["MCP9600"] * 4
        assert info.details["mcp9600_found"] == [True, True, True, True]
        assert info.details["config"]["telem_period_ms"] == 100
        assert info.details["config"]["watchdog_ms"] == 500
        assert info.details["config"]["cutoff_c16"] == 250 * 16
        assert info.details["link"]["crc_errors"] == 0
        assert info.details["emulator"]["trace"].endswith("trace.txt")
        s = heat_until(
            rig, [0, 0, 0, 0], lambda s: not s.status & RigStatus.FORCE_MISSING and not any(s.channel_status)
        )
        assert all(abs(t - 35.16) < 0.5 for t in s.temps_c), s
        assert s.force_n == pytest.approx(0.2, abs=0.05)  # the model's preload, through the calibrated HX711
        assert s.channel_status == (0, 0, 0, 0) and s.status == 0
        assert rig.info.details["hx711_found"]
        harness = rig.harness
    finally:
        rig.close()
    assert not harness.running
    assert harness.final_stats["duty"] == [0, 0, 0, 0]
    assert (tmp_path / "trace.txt").read_text().splitlines()[-1].endswith("exit")


def test_missing_sensor_is_reported_and_its_wire_never_heats():
    rig = open_emulated_rig(sensors=3)
    try:
        assert rig.info.details["mcp9600_found"] == [True, True, True, False]
        s = heat_until(rig, [0.3] * 4, lambda s: rig.harness.stats()["duty"][0] > 0.29)
        assert (
            s.channel_status[3] & ChannelStatus.SENSOR_MISSING and s.channel_status[3] & ChannelStatus.HEATER_DISABLED
        )
        assert math.isnan(s.temps_c[3]) and s.sensor_fault(3)
        assert rig.harness.stats()["duty"][3] == 0
    finally:
        rig.close()


def test_telemetry_arrives_at_the_set_period():
    rig = open_emulated_rig(telemetry_period_ms=50)
    try:
        assert rig.config.telem_period_ms == 50
        start = len(rig.telemetry_history())
        assert wait_until(lambda: len(rig.telemetry_history()) >= start + 21)
        tel = [t for _, t in rig.telemetry_history()[start:]]
        steps = [b.t_ms - a.t_ms for a, b in zip(tel, tel[1:])]
        # The MCU's timer sets the pace: every step is the period (millis() ticks every 1.024 ms, so +-1 ms).
        assert all(49 <= d <= 51 for d in steps), steps
        assert abs((tel[-1].t_ms - tel[0].t_ms) - 50 * len(steps)) <= 2
        st = rig.link_stats()
        assert st["lost_frames"] == 0 and st["crc_errors"] == 0 and st["mcu_rx_crc_errors"] == 0
    finally:
        rig.close()


def test_duty_command_appears_in_the_timer_registers(tmp_path):
    trace = tmp_path / "trace.txt"
    rig = open_emulated_rig(trace=trace)
    try:
        want = [0.1, 0.25, 0.5, 0.9]
        # Wait for the telemetry too: under load its next frame can lag the timer registers (a race seen here).
        heat_until(
            rig,
            want,
            lambda s: (
                all(abs(a - b) < 1e-3 for a, b in zip(rig.harness.stats()["duty"], want))
                and rig.last_telemetry() is not None
                and [w.duty for w in rig.last_telemetry().wires] == [1000, 2500, 5000, 9000]
            ),
        )
        duty = rig.harness.stats()["duty"]
        # OCRnx / TOP with TOP = 1999: the firmware's 1/10000 duty rounds to 1/2000 steps.
        assert duty == pytest.approx(want, abs=1 / 2000)
        # The telemetry frame after the registers changed reports the applied duties.
        assert wait_until(
            lambda: [w.duty for w in rig.last_telemetry().wires] == [1000, 2500, 5000, 9000], timeout_s=0.3
        )
        # Full on and off are plain pin levels (the comparator disconnected).
        heat_until(rig, [1.0, 0.0, 1.0, 0.0], lambda s: rig.harness.stats()["duty"] == [1.0, 0.0, 1.0, 0.0])
    finally:
        rig.close()
    lines = [rest for _, rest in read_trace(trace)]
    assert ["duty", "2", "0.500000"] in lines and ["duty", "0", "1.000000"] in lines


KILLED_HOST = """
import sys, time
from smatui.rig.serial_rig import SerialRig
rig = SerialRig.open(port=sys.argv[1], boot_wait_s=0)
while True:
    rig.set_duties([0.4, 0.4, 0.4, 0.4])
    print("heating", flush=True)
    time.sleep(0.1)
"""


def test_silent_host_turns_every_pwm_off_within_the_watchdog_time(tmp_path):
    trace = tmp_path / "trace.txt"
    harness = Harness(trace=trace)
    host = None
    try:
        env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        host = subprocess.Popen(
            [sys.executable, "-c", KILLED_HOST, harness.pty], stdout=subprocess.PIPE, text=True, env=env
        )
        assert host.stdout.readline().strip() == "heating"
        assert wait_until(lambda: harness.stats()["duty"] == pytest.approx([0.4] * 4, abs=1e-3))
        os.kill(host.pid, signal.SIGKILL)  # the host goes silent mid-run, heaters on
        host.wait()
        assert wait_until(lambda: harness.stats()["duty"] == [0, 0, 0, 0], timeout_s=3.0)
        assert wait_until(lambda: harness.stats()["mcu_status"] & RigStatus.WATCHDOG_TRIPPED)

        events = read_trace(trace)
        t_last_host = max(t for t, ev in events if ev[0] == "host")
        t_off = {int(ev[1]): t for t, ev in events if ev[0] == "duty" and float(ev[2]) == 0.0 and t > t_last_host}
        assert sorted(t_off) == [0, 1, 2, 3]
        for wire, t in t_off.items():
            # Emulated seconds: within the 500 ms watchdog (+ one loop pass), and not before it.
            assert 0.49 <= t - t_last_host <= 0.52, (wire, t - t_last_host)

        # A new host connecting sees the trip, clears it, and nothing heats until it asks.
        rig = SerialRig.open(port=harness.pty, boot_wait_s=0)
        try:
            assert rig.info.details["status_at_connect"] & RigStatus.WATCHDOG_TRIPPED
            s = rig.read_sample()
            assert not s.status & RigStatus.WATCHDOG_TRIPPED
            assert [w.duty for w in rig.last_telemetry().wires] == [0, 0, 0, 0]
        finally:
            rig.close()
    finally:
        if host and host.poll() is None:
            host.kill()
            host.wait()
        harness.stop()


def test_wire_above_the_cutoff_is_turned_off_while_the_host_asks_for_heat():
    # Real heating through the thermal model, with a low cut-off so it is reached in about 0.4 s at full duty.
    rig = open_emulated_rig(cutoff_c=45.0)
    try:
        s = heat_until(rig, [1.0, 0.2, 0.2, 0.2], lambda s: s.channel_status[0] & ChannelStatus.OVERTEMP_CUTOFF)
        assert s.channel_status[0] & ChannelStatus.HEATER_DISABLED
        for _ in range(5):  # the host keeps asking for full heat
            rig.set_duties([1.0, 0.2, 0.2, 0.2])
            time.sleep(0.1)
        st = rig.harness.stats()
        # The cut-off drops the master enable: every wire stops and the supply is cut.
        assert st["duty"][0] == 0 and st["duty"][1] == 0 and st["supply_on"] == 0
        assert rig.last_telemetry().status & RigStatus.SUPPLY_OFF
        assert st["temp_c"][0] < 45.0 + 6.0  # switched off within a conversion or two of crossing
        assert rig.last_telemetry().wires[0].duty == 0
        # A cut-off above the build's ceiling (250 degC) is refused.
        with pytest.raises(RigError, match="refused"):
            rig.set_config(3, 300 * 16)
        # A plain CLEAR_FAULT (what the program sends at connect and run start) does not release the latch ...
        rig.set_config(3, 250 * 16)
        rig.clear_faults()
        time.sleep(0.3)
        rig.set_duties([0.1, 0.2, 0.2, 0.2])
        time.sleep(0.3)
        assert rig.harness.stats()["duty"][0] == 0
        # ... the operator's release does, once the wire is below the cut-off.
        rig.clear_faults(release_temperature_latches=True)
        heat_until(rig, [0.1, 0.2, 0.2, 0.2], lambda s: rig.harness.stats()["duty"][0] > 0.09)
        assert rig.harness.stats()["supply_on"] == 1
    finally:
        rig.close()


def test_forced_overtemperature_at_the_default_cutoff():
    rig = open_emulated_rig()
    try:
        heat_until(rig, [0.3] * 4, lambda s: rig.harness.stats()["duty"] == pytest.approx([0.3] * 4, abs=1e-3))
        rig.harness.hold_temperature(2, 260.0)
        s = heat_until(rig, [0.3] * 4, lambda s: s.channel_status[2] & ChannelStatus.OVERTEMP_CUTOFF)
        assert s.temps_c[2] == pytest.approx(260.0, abs=0.1)
        assert wait_until(lambda: rig.harness.stats()["duty"][2] == 0)
        # Every wire stops with it: the master enable cuts the supply, as for a MOSFET stuck on.
        assert wait_until(lambda: rig.harness.stats()["duty"][1] == 0 and rig.harness.stats()["supply_on"] == 0)
    finally:
        rig.close()


def test_open_thermocouple_turns_its_wire_off_and_is_reported(tmp_path):
    # Only an MCP9601 can see an open input (an MCP9600 says "input range": tests/rig/test_emulated_faults.py).
    trace = tmp_path / "trace.txt"
    rig = open_emulated_rig(trace=trace, mcp9601=[1])
    try:
        heat_until(rig, [0.3] * 4, lambda s: rig.harness.stats()["duty"] == pytest.approx([0.3] * 4, abs=1e-3))
        rig.harness.set_open_thermocouple(1)
        s = heat_until(rig, [0.3] * 4, lambda s: s.channel_status[1] & ChannelStatus.TC_OPEN)
        assert math.isnan(s.temps_c[1]) and s.sensor_fault(1) == ChannelStatus.TC_OPEN
        assert s.channel_status[1] & ChannelStatus.HEATER_DISABLED
        assert wait_until(lambda: rig.harness.stats()["duty"][1] == 0)
        st = rig.harness.stats()
        assert st["duty"][0] == pytest.approx(0.3, abs=1e-3) and st["duty"][3] == pytest.approx(0.3, abs=1e-3)
        # Repaired: the wire heats again when the host asks.
        rig.harness.set_open_thermocouple(1, False)
        heat_until(rig, [0.3] * 4, lambda s: not s.channel_status[1] and rig.harness.stats()["duty"][1] > 0.29)
    finally:
        rig.close()
    events = read_trace(trace)
    assert any(ev == ["inject", "open", "1", "1"] for _, ev in events)
    # "mcu status <rig> wires <w0> <w1> ...": wire 1 open (0x01) and switched off (0x20)
    assert any(ev[:2] == ["mcu", "status"] and ev[5] == "0x21" for _, ev in events)
