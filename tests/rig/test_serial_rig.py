"""SerialRig against a scripted board on a pseudo-terminal (no toolchain needed).

The fake board speaks protocol v2 through smatui.rig.protocol and can be told to misbehave: skip sequence
numbers, corrupt frames, fall silent, reboot, speak another protocol version. The real firmware gets the
same checks in the emulator (test_emulated.py).
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
from types import SimpleNamespace

import pytest

from smatui.rig import protocol as p
from smatui.rig import usb_boards
from smatui.rig.base import LinkLost, Rig, RigError, RigStatus
from smatui.rig.serial_rig import SerialRig


def wait_until(cond, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


class FakeBoard:
    def __init__(
        self,
        *,
        proto=p.PROTO_VERSION,
        fw="smatui-fw 0.3.0",
        n_wires=4,
        answer=True,
        boot_after_s=None,
        bootloader_quiet_s=None,
    ):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # else the line discipline echoes our bytes back
        self.port = os.ttyname(self.slave)
        self.proto, self.fw, self.n_wires, self.answer = proto, fw, n_wires, answer
        self.period_s = 0.1
        self.duties = [0] * 4
        self.config = {}
        self.received: list[tuple[float, int]] = []
        self.status = RigStatus.RESET_SEEN
        self.telemetry_on = boot_after_s is None
        self.booted = boot_after_s is None
        self.boot_at = time.monotonic() + (boot_after_s or 0)
        self.bytes_before_boot = 0
        # Like the stk500v2 bootloader: boots only after this long without receiving a byte (each one restarts it).
        self.bootloader_quiet_s = bootloader_quiet_s
        if bootloader_quiet_s is not None:
            self.booted = self.telemetry_on = False
            self.boot_at = time.monotonic() + bootloader_quiet_s
        self.hx_raw = [84000]
        self.n_telemetry = 0
        self.skip_seq = 0
        self.corrupt_next = 0
        self.seq = 0
        self.dec = p.FrameDecoder()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send(self, type_, payload=b""):
        self.seq = (self.seq + self.skip_seq) & 0xFF
        self.skip_seq = 0
        frame = bytearray(p.encode_frame(type_, self.seq, payload))
        self.seq = (self.seq + 1) & 0xFF
        if self.corrupt_next:
            self.corrupt_next -= 1
            frame[6] ^= 0x10
        os.write(self.master, bytes(frame))

    def reboot(self):
        self.seq = 0
        self.status |= RigStatus.RESET_SEEN
        self.send(p.T_HELLO, self._hello())

    def _hello(self):
        return p.Hello(self.proto, self.n_wires, 4, 0x8F, 1, self.fw).to_payload()

    def _telemetry(self, now):
        wires = tuple(p.WireTelemetry(40 * 16 + i, 10, self.duties[i], 0) for i in range(self.n_wires))
        raw = self.hx_raw[self.n_telemetry % len(self.hx_raw)]
        self.n_telemetry += 1
        chips = (p.CHIP_MCP9600, p.CHIP_MCP9601, p.CHIP_MCP9600, p.CHIP_NONE)[: self.n_wires]
        return p.Telemetry(
            int(now * 1000) & 0xFFFFFFFF, int(self.status), 0, wires, raw, 1234, 10, 0, 0, 0, chips, (0,) * self.n_wires
        ).to_payload()

    def _handle(self, f):
        self.received.append((time.monotonic(), f.type))
        if not self.answer:
            return
        if f.type == p.T_HELLO_REQ:
            self.send(p.T_HELLO, self._hello())
            return
        if f.type == p.T_GET_CONFIG:
            c = self.config
            cfg = p.Config(c.get(1, 100), c.get(2, 500), c.get(3, 4000), c.get(4, 500), c.get(5, 4), c.get(6, 0), 5e-5)
            self.send(p.T_CONFIG, cfg.to_payload())
            return
        result = p.R_OK
        if f.type == p.T_SET_CONFIG:
            param, value = p.struct.unpack("<Bi", f.payload)
            if param == p.P_WATCHDOG_MS and not 100 <= value <= 5000:
                result = p.R_BAD_VALUE
            else:
                self.config[param] = value
                if param == p.P_TELEM_PERIOD_MS:
                    self.period_s = value / 1000
        elif f.type == p.T_CLEAR_FAULT:
            self.status &= ~(RigStatus.RESET_SEEN | RigStatus.WATCHDOG_TRIPPED)
        elif f.type == p.T_SET_DUTY:
            n = f.payload[0]
            self.duties = list(p.struct.unpack(f"<{n}H", f.payload[1:])) + [0] * (4 - n)
        self.send(p.T_ACK, p.Ack(f.type, f.seq, result).to_payload())

    def _run(self):
        next_t = time.monotonic()
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.005)
            now = time.monotonic()
            if r:
                data = os.read(self.master, 4096)
                if not self.booted:
                    self.bytes_before_boot += len(data)  # a bootloader would have swallowed these
                    if self.bootloader_quiet_s is not None:
                        self.boot_at = now + self.bootloader_quiet_s
                    continue
                for f in self.dec.feed(data):
                    self._handle(f)
            if not self.booted and now >= self.boot_at:
                self.booted = True
                self.telemetry_on = True
                self.send(p.T_HELLO, self._hello())
            if self.telemetry_on and now >= next_t:
                self.send(p.T_TELEMETRY, self._telemetry(now))
                next_t = now + self.period_s

    def types_received(self):
        return [t for _, t in self.received]

    def close(self):
        self._stop.set()
        self._thread.join(1)
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def board():
    b = FakeBoard()
    yield b
    b.close()


def open_rig(board, **kw):
    opts = dict(boot_wait_s=0, telemetry_period_ms=50, handshake_timeout_s=2.0)
    opts.update(kw)
    return SerialRig.open(port=board.port, **opts)


def test_handshake_configures_the_firmware_and_streams(board):
    rig = open_rig(board, watchdog_ms=300, cutoff_c=200.0, load_cell=(84000, 5e-5))
    try:
        assert isinstance(rig, Rig)
        assert board.config[p.P_TELEM_PERIOD_MS] == 50
        assert board.config[p.P_WATCHDOG_MS] == 300
        assert board.config[p.P_CUTOFF_C16] == 3200
        assert board.config[p.P_HX_TARE] == 84000
        assert p.T_CLEAR_FAULT in board.types_received()
        info = rig.info
        assert info.backend == "serial" and info.port == board.port
        assert info.firmware_version == "smatui-fw 0.3.0" and info.n_channels == 4
        assert info.details["thermocouple_chips"] == ["MCP9600", "MCP9601", "MCP9600", None]
        assert info.details["protocol_version"] == p.PROTO_VERSION
        assert info.details["status_at_connect"] & RigStatus.RESET_SEEN
        assert info.details["link"]["crc_errors"] == 0
        s = rig.read_sample()
        assert s.temps_c == (40.0, 40 + 1 / 16, 40 + 2 / 16, 40 + 3 / 16)
        assert s.force_n == pytest.approx(1.234)
        assert s.status == 0 and s.channel_status == (0, 0, 0, 0)
        # Called again, it waits at most one period for a newer frame, else returns the newest it has.
        later = [rig.read_sample() for _ in range(4)]
        assert all(x.seq >= s.seq for x in later)
        assert later[-1].seq > s.seq and later[-1].t_s > s.t_s
    finally:
        rig.close()


def test_set_duties_reach_the_board_clamped(board):
    rig = open_rig(board)
    try:
        rig.set_duties([0.25, 0.5])
        assert wait_until(lambda: board.duties == [2500, 5000, 0, 0])
        rig.set_duties([1.5, float("nan"), -1, 0.0001])
        assert wait_until(lambda: board.duties == [10000, 0, 0, 1])
        with pytest.raises(ValueError):
            rig.set_duties([0.1] * 5)
    finally:
        rig.close()


def test_close_turns_every_heater_off_and_is_idempotent(board):
    rig = open_rig(board)
    rig.set_duties([0.5, 0.5, 0.5, 0.5])
    assert wait_until(lambda: board.duties == [5000] * 4)
    rig.close()
    assert wait_until(lambda: board.duties == [0] * 4)
    rig.close()
    rig.all_off()  # never raises, even closed
    with pytest.raises(LinkLost):
        rig.read_sample()
    with pytest.raises(LinkLost):
        rig.set_duties([0.1])


def test_keepalive_feeds_the_watchdog_while_idle(board):
    rig = open_rig(board, keepalive_s=0.1)
    try:
        n0 = board.types_received().count(p.T_PING)
        assert wait_until(lambda: board.types_received().count(p.T_PING) >= n0 + 3)
        assert rig.link_stats()["rtt_ms_last"] is not None
    finally:
        rig.close()


def test_lost_frames_and_crc_errors_are_counted(board):
    rig = open_rig(board)
    try:
        board.skip_seq = 3
        assert wait_until(lambda: rig.link_stats()["lost_frames"] == 3)
        board.corrupt_next = 2
        assert wait_until(lambda: rig.link_stats()["crc_errors"] == 2)
        assert wait_until(lambda: rig.link_stats()["lost_frames"] == 5)  # the two corrupt frames are missing too
        assert rig.info.details["link"]["crc_errors"] == 2
        s = rig.read_sample()
        assert math.isfinite(s.temps_c[0])
    finally:
        rig.close()


def test_stale_telemetry_is_flagged(board):
    rig = open_rig(board, stale_after_s=0.15, link_timeout_s=5.0)
    try:
        assert not rig.read_sample().status & RigStatus.STALE
        board.telemetry_on = False
        time.sleep(0.3)
        s = rig.read_sample()
        assert s.status & RigStatus.STALE
        assert rig.link_stats()["stale_samples"] >= 1
    finally:
        rig.close()


def test_silence_is_a_lost_link_and_reconnect_restores_it(board):
    rig = open_rig(board, link_timeout_s=0.3)
    try:
        board.telemetry_on = False
        assert wait_until(lambda: not rig.link_ok)
        with pytest.raises(LinkLost, match="no telemetry"):
            rig.read_sample()
        with pytest.raises(LinkLost):
            rig.set_duties([0.2])
        board.telemetry_on = True
        rig.reconnect()
        assert rig.link_ok
        assert math.isfinite(rig.read_sample().temps_c[0])
        st = rig.link_stats()
        assert st["reconnects"] == 1 and st["links_lost"] == 1
    finally:
        rig.close()


def test_board_reboot_is_a_lost_link(board):
    rig = open_rig(board)
    try:
        rig.read_sample()
        board.reboot()
        assert wait_until(lambda: not rig.link_ok)
        with pytest.raises(LinkLost, match="restarted"):
            rig.read_sample()
    finally:
        rig.close()


def test_refused_configuration_says_so(board):
    rig = open_rig(board)
    try:
        with pytest.raises(RigError, match="refused"):
            rig.set_config(p.P_WATCHDOG_MS, 60000)
        assert rig.link_stats()["naks"] == 1
        rig.set_load_cell(tare_counts=1000)
        assert board.config[p.P_HX_TARE] == 1000
        assert rig.tare() == 84000 and board.config[p.P_HX_TARE] == 84000
    finally:
        rig.close()


@pytest.mark.parametrize("proto", [1, 2, 4])
def test_wrong_protocol_version_is_refused(proto):
    # v1 firmware renews heat permission on PING, v2 on CLEAR_FAULT and on a replayed SET_DUTY: an old board must
    # be reflashed, not used.
    b = FakeBoard(proto=proto, fw="smatui-fw 0.1.0")
    try:
        with pytest.raises(RigError, match=rf"protocol v{proto}.*needs.*protocol v3.*flash"):
            open_rig(b)
    finally:
        b.close()


def test_foreign_firmware_is_refused():
    b = FakeBoard(fw="Grbl 1.1h")
    try:
        with pytest.raises(RigError, match="Grbl"):
            open_rig(b)
    finally:
        b.close()


def test_silent_board_gives_a_clear_error():
    b = FakeBoard(answer=False)
    try:
        with pytest.raises(RigError, match="no answer.*firmware flashed"):
            open_rig(b, handshake_timeout_s=0.5)
    finally:
        b.close()


def test_waits_for_the_boot_hello_before_talking():
    # A real Mega resets on open; its bootloader must not receive our bytes.
    b = FakeBoard(boot_after_s=0.4)
    try:
        rig = open_rig(b, boot_wait_s=2.0)
        try:
            assert b.bytes_before_boot == 0
            assert rig.info.firmware_version == "smatui-fw 0.3.0"
        finally:
            rig.close()
    finally:
        b.close()


def test_discovery_by_usb_id(monkeypatch):
    ports = []
    monkeypatch.setattr(usb_boards.list_ports, "comports", lambda: ports)
    with pytest.raises(RigError, match="2341:0042.*--port"):
        usb_boards.discover_port()
    ports.append(SimpleNamespace(device="/dev/ttyUSB7", vid=0x0403, pid=0x6001))  # an FTDI cable: not ours
    ports.append(SimpleNamespace(device="/dev/ttyS0", vid=None, pid=None))
    with pytest.raises(RigError, match="no Arduino Mega"):
        usb_boards.discover_port()
    ports.append(SimpleNamespace(device="/dev/ttyACM0", vid=0x2341, pid=0x0042))
    assert usb_boards.discover_port() == "/dev/ttyACM0"
    ports.append(SimpleNamespace(device="/dev/ttyUSB0", vid=0x1A86, pid=0x7523))
    with pytest.raises(RigError, match="several boards.*ttyACM0.*ttyUSB0"):
        usb_boards.discover_port()


def test_open_without_port_uses_discovery(monkeypatch, board):
    monkeypatch.setattr(
        usb_boards.list_ports, "comports", lambda: [SimpleNamespace(device=board.port, vid=0x2341, pid=0x0010)]
    )
    rig = SerialRig.open(boot_wait_s=0, telemetry_period_ms=50)
    try:
        assert rig.port == board.port
    finally:
        rig.close()


def test_missing_port_gives_a_clear_error():
    with pytest.raises(RigError, match="cannot open serial port /dev/does-not-exist"):
        SerialRig.open(port="/dev/does-not-exist")


def test_factory_opens_serial(board):
    from smatui.rig.factory import open_rig as factory_open

    rig = factory_open("serial", port=board.port, boot_wait_s=0, telemetry_period_ms=50)
    try:
        assert isinstance(rig, SerialRig) and rig.info.backend == "serial"
    finally:
        rig.close()


def test_the_host_never_renews_heat_by_itself(board):
    """The reader thread keeps the link with PINGs only: heat permission comes from set_duties alone (the firmware
    lets the heaters go off when it stops), so a hung control loop cannot leave a duty on."""
    rig = open_rig(board, keepalive_s=0.1)
    try:
        rig.set_duties([0.3, 0, 0, 0])
        assert wait_until(lambda: board.types_received().count(p.T_SET_DUTY) == 1)
        n_duty = 1
        n_ping = board.types_received().count(p.T_PING)
        time.sleep(1.0)
        assert board.types_received().count(p.T_SET_DUTY) == n_duty
        assert board.types_received().count(p.T_PING) >= n_ping + 3
    finally:
        rig.close()


def test_handshake_recovers_when_its_requests_keep_the_board_in_the_bootloader():
    """Asking right away (boot_wait_s=0) keeps a Mega's bootloader waiting; the host goes quiet and the board boots."""
    b = FakeBoard(bootloader_quiet_s=0.5)
    try:
        rig = open_rig(b, boot_wait_s=0, boot_quiet_s=0.8, handshake_timeout_s=4.0)
        try:
            assert b.bytes_before_boot > 0 and rig.link_ok
            assert rig.link_stats()["quiet_recoveries"] == 1
        finally:
            rig.close()
    finally:
        b.close()


def test_reconnect_finds_the_board_under_a_new_device_name(monkeypatch):
    first = FakeBoard()
    second = None
    ports = [SimpleNamespace(device=first.port, vid=0x2341, pid=0x0042, serial_number="7543")]
    monkeypatch.setattr(usb_boards.list_ports, "comports", lambda: ports)
    try:
        rig = open_rig(first)
        try:
            assert rig.info.details["usb_id"] == "2341:0042"
            first.close()  # unplugged: the port fails
            assert wait_until(lambda: not rig.link_ok)
            with pytest.raises(LinkLost):
                rig.read_sample()
            second = FakeBoard()  # back, as another device, with the same USB id
            ports[:] = [
                SimpleNamespace(device=second.port, vid=0x2341, pid=0x0042, serial_number="7543"),
                SimpleNamespace(device="/dev/ttyACM9", vid=0x2341, pid=0x0042, serial_number="other"),
            ]
            rig.reconnect(wait_s=1.0)
            assert rig.port == second.port and rig.link_ok
            rig.read_sample()
        finally:
            rig.close()
    finally:
        if second is not None:
            second.close()


def test_tare_is_the_mean_of_many_conversions(board):
    board.hx_raw = [84000, 84010, 84020, 84030]
    rig = open_rig(board)
    try:
        tare = rig.tare(n_samples=8)
        assert tare == 84015  # one reading would have given one of the four values
        assert board.config[p.P_HX_TARE] == 84015
    finally:
        rig.close()


def test_telemetry_that_changes_its_wire_count_mid_run_is_a_lost_link(board):
    # Issue 11: the loop then wrote rows of the wrong width (a traceback); now it is one line, a lost link.
    rig = open_rig(board)
    try:
        assert len(rig.read_sample().temps_c) == 4
        board.n_wires = 2
        assert wait_until(lambda: not rig.link_ok)
        with pytest.raises(LinkLost, match="from 4 to 2 wires"):
            rig.read_sample()
    finally:
        rig.close()
