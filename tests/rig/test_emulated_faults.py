"""The firmware against an emulator that lies like real hardware (issue 10, board side; marked `emulator`).

Each test starts its own harness in real time (2-5 s each). Timing bounds use the emulator's own clock (trace
timestamps), never the wall clock.
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import pytest

from smatui.rig import protocol as p
from smatui.rig.base import ChannelStatus, RigStatus
from smatui.rig.emulated import APT_PACKAGES, ensure_built, open_emulated_rig, toolchain_problem

pytestmark = pytest.mark.emulator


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
    """Ask for `duties` every 100 ms, as the control loop does, until cond(sample) holds."""
    deadline = time.monotonic() + timeout_s
    s = None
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


def test_pings_alone_do_not_keep_the_heaters_on(tmp_path):
    """Duty 0.3 set once, then only the reader thread's PINGs for 2 s: every PWM is 0 within 0.6 s of the last
    SET_DUTY (the watchdog time is 0.5 s), the link stays up and the firmware says why."""
    trace = tmp_path / "trace.txt"
    rig = open_emulated_rig(trace=trace, keepalive_s=0.1)
    try:
        heat_until(rig, [0.3] * 4, lambda s: rig.harness.stats()["duty"] == pytest.approx([0.3] * 4, abs=1e-3))
        rig.set_duties([0.3] * 4)  # the control loop "hangs" after this one
        time.sleep(2.0)
        s = rig.read_sample()
        assert rig.link_ok, rig.link_stats()
        assert s.status & RigStatus.HEAT_EXPIRED and s.status & RigStatus.WATCHDOG_TRIPPED
        assert rig.harness.stats()["duty"] == [0, 0, 0, 0]
    finally:
        rig.close()
    events = read_trace(trace)
    last_duty = max(t for t, ev in events if ev[:2] == ["host", "0x02"] and t < events[-1][0] - 1.0)
    pings_after = [t for t, ev in events if ev[:2] == ["host", "0x03"] and t > last_duty]
    assert len(pings_after) >= 10  # the link was kept alive all along
    off = [t for t, ev in events if ev[0] == "duty" and float(ev[2]) == 0 and t > last_duty]
    assert len(off) >= 4
    assert max(sorted(off)[:4]) - last_duty <= 0.6


def test_a_ping_flood_keeps_telemetry_flowing_without_a_board_reset(tmp_path):
    """2 s of valid PINGs at 85 % of the line rate (their ACKs would need 120 % of it): the firmware drops answers,
    keeps sending telemetry, and its hardware watchdog never resets it. (Faster than the line, the flood would
    only fill the pty and block the rig's own writes: that is the host's problem, not the board's.)"""
    rig = open_emulated_rig(trace=tmp_path / "trace.txt")
    stop = threading.Event()

    def flood():
        fd = os.open(rig.port, os.O_WRONLY | os.O_NOCTTY)  # a second writer on the pty: the reader is untouched
        enc = p.Encoder()
        per_10ms = 14  # 14 x 7 bytes per 10 ms = 9800 B/s of the 11520 B/s a 115200-baud line carries
        try:
            next_t = time.monotonic()
            while not stop.is_set():
                os.write(fd, b"".join(enc.frame(p.T_PING)[1] for _ in range(per_10ms)))
                next_t += 0.01
                time.sleep(max(0.0, next_t - time.monotonic()))
        finally:
            os.close(fd)

    try:
        rig.read_sample()
        start = len(rig.telemetry_history())
        t0 = rig.last_telemetry().t_ms
        th = threading.Thread(target=flood, daemon=True)
        th.start()
        time.sleep(2.0)
        stop.set()
        th.join(2.0)
        tel = [t for _, t in rig.telemetry_history()[start:]]
        assert len(tel) >= 15, len(tel)  # 100 ms telemetry all through the flood
        assert rig.link_ok, rig.link_stats()  # no reboot HELLO, no clock going back
        assert tel[-1].t_ms > t0 and not tel[-1].status & RigStatus.RESET_SEEN
        assert tel[-1].tx_dropped > 0  # answers gave way to telemetry
        st = rig.harness.stats()
        assert st["host_frames"] > 1000
        rig.read_sample()
    finally:
        stop.set()
        rig.close()


def test_hx711_stuck_low_is_flagged_and_its_force_is_not_used():
    rig = open_emulated_rig()
    try:
        s = heat_until(rig, [0] * 4, lambda s: not s.status & RigStatus.FORCE_MISSING)
        assert s.force_n == pytest.approx(0.2, abs=0.05)
        assert rig.last_telemetry().force_age_ms < 30  # 80 Hz: a fresh conversion every 12.5 ms
        rig.harness.set_hx_stuck_low(True)
        s = heat_until(rig, [0] * 4, lambda s: s.status & RigStatus.FORCE_STUCK)
        assert math.isnan(s.force_n)
        assert rig.last_telemetry().force_flags & p.HX_STUCK_LOW
        s = heat_until(rig, [0] * 4, lambda s: s.status & RigStatus.FORCE_MISSING)
        assert rig.last_telemetry().force_age_ms >= 500
        rig.harness.set_hx_stuck_low(False)
        s = heat_until(rig, [0] * 4, lambda s: not s.status & (RigStatus.FORCE_MISSING | RigStatus.FORCE_STUCK))
        assert s.force_n == pytest.approx(0.2, abs=0.05)
        rig.harness.set_hx_stuck_value(True)
        s = heat_until(rig, [0] * 4, lambda s: s.status & RigStatus.FORCE_STUCK)
        assert rig.last_telemetry().force_flags & p.HX_STUCK_VALUE and math.isnan(s.force_n)
    finally:
        rig.close()


def test_10hz_load_cell_settles_and_is_used():
    rig = open_emulated_rig(hx_rate_hz=10)
    try:
        heat_until(rig, [0] * 4, lambda s: not s.status & RigStatus.FORCE_MISSING)
        tel = rig.last_telemetry()
        assert tel.force_flags & p.HX_RATE_10HZ and not tel.force_flags & p.HX_SETTLING
        forces = []
        for _ in range(10):
            forces.append(heat_until(rig, [0] * 4, lambda s: True).force_n)
            assert rig.last_telemetry().force_age_ms < 200
        # The harness makes unsettled conversions ~2 N off: none of them got through.
        assert all(f == pytest.approx(0.2, abs=0.05) for f in forces), forces
        assert rig.harness.stats()["hx_rate_hz"] == 10
        assert rig.tare(n_samples=8) == pytest.approx(84000 + 0.2 * 20000, abs=30)
    finally:
        rig.close()


def test_mcp9600_and_mcp9601_status_bits_chip_reset_and_no_lost_conversions():
    rig = open_emulated_rig(mcp9601=[1, 3])
    try:
        heat_until(rig, [0.2] * 4, lambda s: rig.harness.stats()["duty"][0] > 0.19)
        assert rig.info.details["thermocouple_chips"] == ["MCP9600", "MCP9601", "MCP9600", "MCP9601"]
        # Open input: the MCP9601 says open circuit; the MCP9600 cannot, it says "input range".
        rig.harness.set_open_thermocouple(1)
        rig.harness.set_open_thermocouple(0)
        s = heat_until(rig, [0.2] * 4, lambda s: s.channel_status[1] & ChannelStatus.TC_OPEN and s.channel_status[0])
        assert s.channel_status[0] & ChannelStatus.TC_RANGE and not s.channel_status[0] & ChannelStatus.TC_OPEN
        assert math.isnan(s.temps_c[0]) and math.isnan(s.temps_c[1])
        assert wait_until(lambda: rig.harness.stats()["duty"][:2] == [0, 0])
        # Short: the MCP9601 flags it; an MCP9600 just reads the cold junction.
        rig.harness.set_shorted_thermocouple(3)
        s = heat_until(rig, [0.2] * 4, lambda s: s.channel_status[3] & ChannelStatus.TC_SHORT)
        assert s.channel_status[3] & ChannelStatus.HEATER_DISABLED
        # A brown-out resets wire 2's chip to 18-bit: found within the re-check round (1 s) and configured again.
        assert rig.harness.stats()["device_cfg"][2] == 0x20
        rig.harness.reset_chip(2)
        assert rig.harness.stats()["device_cfg"][2] == 0
        heat_until(rig, [0.2] * 4, lambda s: rig.last_telemetry().chip_resets[2] == 1, timeout_s=3.0)
        st = rig.harness.stats()
        assert st["device_cfg"][2] == 0x20 and rig.last_telemetry().chip_resets == (0, 0, 1, 0)
        # Clearing data-ready before reading never throws a conversion away.
        heat_until(rig, [0.2] * 4, lambda s: rig.harness.stats()["t_s"] > 2.0)
        st = rig.harness.stats()
        assert min(st["conversions"]) > 15 and st["lost_conversions"] == [0, 0, 0, 0], (
            st["conversions"],
            st["lost_conversions"],
        )
    finally:
        rig.close()


def test_stuck_sda_is_clocked_free_and_the_sensors_come_back():
    rig = open_emulated_rig()
    try:
        heat_until(rig, [0.2] * 4, lambda s: rig.harness.stats()["duty"][0] > 0.19)
        assert rig.last_telemetry().i2c_recoveries == 0
        rig.harness.set_sda_stuck(True)
        s = heat_until(rig, [0.2] * 4, lambda s: rig.last_telemetry().i2c_recoveries >= 1)
        st = rig.harness.stats()
        assert st["sda_releases"] >= 1 and not st["faults"]["sda_stuck"]
        # Sensors answer again (re-probed within a second) and the wires heat again.
        s = heat_until(rig, [0.2] * 4, lambda s: s.channel_status == (0, 0, 0, 0), timeout_s=4.0)
        assert all(math.isfinite(t) for t in s.temps_c)
        assert rig.info.details["thermocouple_chips"] == ["MCP9600"] * 4
    finally:
        rig.close()


def test_detached_thermocouple_reads_room_temperature_while_the_wire_heats():
    """The harness side of the detached-thermocouple drill: no status bit, the reading stays at room temperature,
    the true wire temperature (for true_peak_temp_c) keeps rising. The physics detector is host-side."""
    rig = open_emulated_rig()
    try:
        heat_until(rig, [0.0] * 4, lambda s: True)
        rig.harness.detach_thermocouple(0)
        s = heat_until(rig, [1.0, 0, 0, 0], lambda s: rig.true_temp_c(0) > 80)  # full duty: there in about a second
        assert s.channel_status[0] == 0 and abs(s.temps_c[0] - 35.16) < 2.0
        assert rig.harness.true_temps_c()[0] > 80
    finally:
        rig.close()


def test_dtr_reset_on_open_waits_out_the_bootloader():
    """Like a real Mega: opening the port resets the board into a 1 s bootloader window that every received byte
    restarts. The rig sends nothing in it; the sketch reads MCUSR 0 (the bootloader cleared it)."""
    rig = open_emulated_rig(dtr_reset=True, boot_ms=1000)
    try:
        st = rig.harness.stats()
        assert st["board_resets"] == 1 and st["boot_bytes_swallowed"] == 0
        assert rig.hello.reset_flags == 0
        heat_until(rig, [0.2] * 4, lambda s: rig.harness.stats()["duty"][0] > 0.19)
        # A board reset mid-run (brown-out, USB glitch): the heaters are off at once and the host hears of it.
        rig.harness.reset_board()
        assert wait_until(lambda: rig.harness.stats()["duty"] == [0, 0, 0, 0], timeout_s=0.1)
        assert wait_until(lambda: not rig.link_ok, timeout_s=4.0)
        rig.reconnect()
        assert rig.link_ok and rig.harness.stats()["board_resets"] == 3  # the reset, then the reopen's DTR reset
    finally:
        rig.close()


def test_serial_overrun_is_counted_and_the_link_survives():
    rig = open_emulated_rig()
    try:
        rig.read_sample()
        rig.harness.overrun(1.0)
        deadline = time.monotonic() + 1.2
        while time.monotonic() < deadline:
            try:
                rig.ping(timeout_s=0.2)
            except Exception:  # noqa: BLE001 - a lost command is what an overrun does
                pass
        assert rig.harness.stats()["overrun_dropped"] > 0
        assert wait_until(lambda: rig.last_telemetry().mcu_crc_errors > 0)
        # Most commands were lost, so the link watchdog tripped (latched): the host clears it and heats again.
        assert rig.read_sample().status & RigStatus.WATCHDOG_TRIPPED
        rig.clear_faults()
        heat_until(rig, [0.2] * 4, lambda s: rig.harness.stats()["duty"][0] > 0.19)
        assert rig.link_ok
    finally:
        rig.close()


def test_a_stuck_mosfet_is_caught_by_the_firmware_and_its_supply_cut():
    """Wire 1's MOSFET fails short while every duty is 0. With no fault the firmware latches nothing over the same
    idle time; with it, the wire's own reading shows the rise, the firmware latches uncommanded heat, drops the
    master enable (the harness's supply switch opens) and the true temperature falls again."""
    rig = open_emulated_rig()
    try:
        time.sleep(4.6)  # every duty 0 since connect: past the firmware's 4 s settle time, the watch is armed
        s = rig.read_sample()
        assert not any(c & ChannelStatus.UNCOMMANDED_HEAT for c in s.channel_status), s
        assert rig.harness.supply_on() and not s.status & RigStatus.SUPPLY_OFF
        room = rig.harness.true_temps_c()[1]
        rig.harness.set_mosfet_stuck(1)
        assert wait_until(lambda: rig.read_sample().channel_status[1] & ChannelStatus.UNCOMMANDED_HEAT, timeout_s=5.0)
        caught_at = rig.harness.true_temps_c()[1]
        s = rig.read_sample()
        assert s.channel_status[1] & ChannelStatus.HEATER_DISABLED and s.status & RigStatus.SUPPLY_OFF
        assert not rig.harness.supply_on()
        assert caught_at - room < 15.0, (room, caught_at)  # 5 degC over the reference, plus a conversion or two
        time.sleep(1.0)
        assert rig.harness.true_temps_c()[1] < caught_at  # the supply is cut: the stuck wire cools
        # Still latched after a plain CLEAR_FAULT: only the operator's release, on a cooled wire, lets go.
        rig.clear_faults()
        assert rig.read_sample().channel_status[1] & ChannelStatus.UNCOMMANDED_HEAT or wait_until(
            lambda: rig.read_sample().channel_status[1] & ChannelStatus.UNCOMMANDED_HEAT, timeout_s=0.5
        )
    finally:
        rig.close()


def test_swapped_thermocouples_read_each_other_s_wire_until_undone():
    rig = open_emulated_rig()
    try:
        heat_until(rig, [0] * 4, lambda s: all(math.isfinite(t) and t < 40 for t in s.temps_c))
        rig.harness.set_tc_swap(0, 1)
        rig.harness.set_temperature(0, 90.0)
        s = heat_until(rig, [0] * 4, lambda s: s.temps_c[1] > 80)
        assert s.temps_c[0] < 40 and rig.harness.true_temps_c()[0] > 80
        rig.harness.set_tc_swap(0)  # each on its own wire again
        s = heat_until(rig, [0] * 4, lambda s: s.temps_c[0] > 70)
        assert s.temps_c[1] < 40
    finally:
        rig.close()
