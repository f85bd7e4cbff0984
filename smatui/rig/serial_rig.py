"""The real board (or the emulated one) over a serial port, speaking protocol v2 (firmware/PROTOCOL.md).

A background thread reads every frame, keeps the newest telemetry as a Sample, counts CRC errors and
lost frames, and pings the board whenever nothing else was sent for ``keepalive_s`` so the firmware's
link watchdog stays fed while the rig sits idle (home screen). A ping never keeps a heater on: only
``set_duties``, which the control loop sends every period, renews the firmware's permission to heat,
so a hung loop in a live process still ends with every heater off. The firmware protects the wires by
itself; this side only ever asks. When telemetry stops for ``link_timeout_s``, the port fails or the
board reboots, every later call raises LinkLost; ``reconnect()`` brings the live view back, finding
the board by its USB id when it comes back under another device name.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import statistics
import threading
import time
from collections.abc import Sequence

import serial
from serial.tools import list_ports

from . import protocol as p
from .base import ChannelStatus, LinkLost, RigError, RigInfo, RigStatus, Sample, clamp_duty

#: USB ids of boards the firmware runs on: Arduino Mega 2560 (R3 and older), arduino.org Mega, CH340 clones.
MEGA_USB_IDS = {
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2A03, 0x0042): "Arduino Mega 2560 R3 (arduino.org)",
    (0x1A86, 0x7523): "CH340 USB serial (Mega clone)",
}
FW_PREFIX = "smatui-fw "
_SENSOR_BITS = ChannelStatus.TC_OPEN | ChannelStatus.TC_SHORT | ChannelStatus.TC_RANGE | ChannelStatus.SENSOR_MISSING
_FORCE_BAD = RigStatus.FORCE_MISSING | RigStatus.FORCE_STUCK


def find_boards() -> list[tuple[str, str]]:
    """(device, description) of every USB serial port whose id is a Mega 2560 or a common clone."""
    found = []
    for port in list_ports.comports():
        if port.vid is not None and (port.vid, port.pid) in MEGA_USB_IDS:
            found.append((port.device, MEGA_USB_IDS[(port.vid, port.pid)]))
    return sorted(found)


def usb_id_of(device: str) -> tuple[int, int, str | None] | None:
    """(vid, pid, serial number) of the USB serial port ``device``; None for a port that is not USB (or not there)."""
    real = os.path.realpath(device)
    for port in list_ports.comports():
        if port.vid is not None and (port.device == device or os.path.realpath(port.device) == real):
            return (port.vid, port.pid, getattr(port, "serial_number", None))
    return None


def find_port_by_usb_id(usb_id: tuple[int, int, str | None]) -> str | None:
    """The device name the board with this USB id has now (it may come back as /dev/ttyACM1 after a replug)."""
    vid, pid, serial_number = usb_id
    matches = [
        port.device
        for port in list_ports.comports()
        if (port.vid, port.pid) == (vid, pid)
        and (serial_number is None or getattr(port, "serial_number", None) == serial_number)
    ]
    if len(matches) == 1 or (serial_number is not None and matches):
        return sorted(matches)[0]
    return None  # gone, or several boards of that type without a serial number to tell them apart


def discover_port() -> str:
    boards = find_boards()
    if not boards:
        ids = ", ".join(f"{v:04x}:{pid:04x}" for v, pid in MEGA_USB_IDS)
        raise RigError(f"no Arduino Mega found on USB (looked for {ids}): plug the board in or pass --port")
    if len(boards) > 1:
        listing = ", ".join(f"{dev} ({desc})" for dev, desc in boards)
        raise RigError(f"several boards found: {listing}: pass --port to choose one")
    return boards[0][0]


class SerialRig:
    """Rig backend for the smatui firmware on a serial port."""

    backend = "serial"

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        telemetry_period_ms: int = 100,
        watchdog_ms: int = 500,
        cutoff_c: float = 250.0,
        stale_ms: int | None = None,
        n_wires: int | None = None,
        load_cell: tuple[int, float] | None = None,
        handshake_timeout_s: float = 5.0,
        boot_wait_s: float = 2.0,
        boot_quiet_s: float = 1.5,
        link_timeout_s: float = 1.0,
        keepalive_s: float = 0.15,
        stale_after_s: float | None = None,
        discovered: bool = False,
    ) -> None:
        self.port = port
        self.baudrate = baudrate
        self.telemetry_period_s = telemetry_period_ms / 1000.0
        self._wanted_config = [(p.P_TELEM_PERIOD_MS, int(telemetry_period_ms)), (p.P_WATCHDOG_MS, int(watchdog_ms))]
        self._wanted_config.append((p.P_CUTOFF_C16, int(round(cutoff_c * 16))))
        if stale_ms is not None:
            self._wanted_config.append((p.P_STALE_MS, int(stale_ms)))
        if n_wires is not None:
            self._wanted_config.append((p.P_N_WIRES, int(n_wires)))
        if load_cell is not None:
            self._wanted_config += [(p.P_HX_TARE, int(load_cell[0])), (p.P_HX_SCALE, float(load_cell[1]))]
        self.handshake_timeout_s = handshake_timeout_s
        self.boot_wait_s = boot_wait_s
        self.boot_quiet_s = boot_quiet_s
        self.usb_id: tuple[int, int, str | None] | None = None
        self.link_timeout_s = link_timeout_s
        self.keepalive_s = keepalive_s
        self.stale_after_s = stale_after_s if stale_after_s is not None else 2.5 * self.telemetry_period_s
        self._discovered = discovered

        self._cond = threading.Condition()
        self._tx_lock = threading.Lock()
        self._ser: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._encoder = p.Encoder()
        self._decoder = p.FrameDecoder()
        self._seq = p.SeqTracker()
        self._stats = collections.Counter()
        self._rtts: collections.deque[float] = collections.deque(maxlen=256)
        self._history: collections.deque[tuple[float, p.Telemetry]] = collections.deque(maxlen=600)
        self._reset_link_state()

    # ---- opening -------------------------------------------------------------------------------------

    @classmethod
    def open(cls, port: str | None = None, **options) -> SerialRig:
        """Find (or take) the port, handshake, configure the firmware and start streaming."""
        discovered = port is None
        rig = cls(port or discover_port(), discovered=discovered, **options)
        rig._start()
        return rig

    def _reset_link_state(self) -> None:
        self._hello: p.Hello | None = None
        self._hello_count = 0
        self._config: p.Config | None = None
        self._acks: collections.OrderedDict[int, p.Ack] = collections.OrderedDict()
        self._pings: dict[int, float] = {}
        self._latest: Sample | None = None
        self._latest_tel: p.Telemetry | None = None
        self._latest_rx = 0.0
        self._latest_id = 0
        self._returned_id = -1
        self._t_wraps = 0
        self._last_t_ms: int | None = None
        self._telemetry_seq = 0
        self._last_tx = 0.0
        self._silent = False  # a drill's dead host: nothing leaves (procedures/drills.py, host-killed)
        self._ready = False  # handshake done: keepalive on, reboots and silence are faults
        self._lost: str | None = None
        self._connect_status = 0

    def _start(self) -> None:
        self._reset_link_state()
        self._seq.reset()
        self._decoder = p.FrameDecoder()
        try:
            self._ser = serial.Serial(self.port, self.baudrate, timeout=0.02, write_timeout=0.5)
        except (serial.SerialException, OSError) as exc:
            raise RigError(
                f"cannot open serial port {self.port} ({exc}): check the cable and that no other program uses it"
            ) from exc
        self.usb_id = usb_id_of(self.port) or self.usb_id  # to find the board again under another name
        try:
            # Whatever a board said before we opened (a pty keeps it) is from before the reset the open causes: a
            # stale HELLO would make us talk into the bootloader.
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError):
            pass
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"smatui-serial-{self.port}", daemon=True)
        self._thread.start()
        try:
            self._handshake()
        except BaseException:
            self._shutdown(heaters_off=True)
            raise

    def _handshake(self) -> None:
        # A real Mega resets when the port opens, and its stk500v2 bootloader restarts its timeout on every byte it
        # receives: send nothing until the firmware's own boot HELLO (or boot_wait_s), then ask (boards that did not
        # reset answer the request).
        with self._cond:
            self._cond.wait_for(lambda: self._hello is not None or self._lost, timeout=self.boot_wait_s)
        deadline = time.monotonic() + self.handshake_timeout_s
        asked = 0
        while True:
            self._check_lost()
            seen = self._hello_count
            self._send(p.T_HELLO_REQ)
            asked += 1
            with self._cond:
                got = self._cond.wait_for(lambda: self._hello_count > seen or self._lost, timeout=0.3)
            if not got and asked % 3 == 0:
                # Unanswered: our own requests may be keeping the board in its bootloader. Go quiet long enough for
                # it to time out and start the firmware, which then says HELLO by itself.
                quiet_s = min(self.boot_quiet_s, max(0.0, deadline - time.monotonic()))
                with self._cond:
                    got = self._cond.wait_for(lambda: self._hello_count > seen or self._lost, timeout=quiet_s)
                if got:
                    self._stats["quiet_recoveries"] += 1
            if got and not self._lost:
                break
            if time.monotonic() > deadline:
                raise RigError(
                    f"no answer from the board on {self.port}: is the smatui firmware flashed? "
                    f"(make -C firmware flash PORT={self.port})"
                )
        hello = self._hello
        assert hello is not None
        if hello.proto_version != p.PROTO_VERSION or not hello.fw_version.startswith(FW_PREFIX):
            raise RigError(
                f"the board runs '{hello.fw_version}' with protocol v{hello.proto_version}, this program needs "
                f"{FW_PREFIX.strip()} with protocol v{p.PROTO_VERSION}: flash it (make -C firmware flash "
                f"PORT={self.port})"
            )
        for param, value in self._wanted_config:
            self._request(
                p.T_SET_CONFIG, p.set_config_payload(param, value), what=f"setting {_PARAM_NAMES[param]}={value}"
            )
        # What the board had latched before we came (a watchdog trip left by a previous host, a reboot): kept for
        # the session record, then cleared. Telemetry arriving after the new period took effect tells.
        with self._cond:
            self._cond.wait_for(
                lambda: self._latest_tel is not None or self._lost, timeout=0.5 + 2 * self.telemetry_period_s
            )
            if self._latest_tel is not None:
                self._connect_status = self._latest_tel.status
        self._request(p.T_CLEAR_FAULT, what="clearing faults")
        self._config = self._get_config()
        with self._cond:
            self._ready = True
            self._last_tx = 0.0
            self._latest_rx = self._latest_rx or time.monotonic()  # silence is measured from here at the latest
            first = self._latest_id
            got = self._cond.wait_for(
                lambda: self._latest_id > first or self._lost, timeout=1.0 + 3 * self.telemetry_period_s
            )
        self._check_lost()
        if not got:
            raise RigError(f"the board on {self.port} answers but sends no telemetry: reset it and try again")

    def _get_config(self) -> p.Config:
        with self._cond:
            self._config = None
        self._send(p.T_GET_CONFIG)
        with self._cond:
            if not self._cond.wait_for(lambda: self._config is not None or self._lost, timeout=0.5) or self._lost:
                raise LinkLost(
                    f"the board on {self.port} did not send its configuration: check the cable and reconnect"
                )
            return self._config

    # ---- the reader thread ---------------------------------------------------------------------------

    def _reader(self) -> None:
        ser = self._ser
        while not self._stop.is_set():
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._stop.is_set():
                    self._mark_lost(f"serial port error ({exc})")
                    # The device is gone (unplugged, re-enumerating): let go of it so it can come back.
                    with self._tx_lock:
                        try:
                            ser.close()
                        except Exception:  # noqa: BLE001
                            pass
                return
            now = time.monotonic()
            if data:
                before = (self._decoder.crc_errors, self._decoder.junk_bytes)
                frames = self._decoder.feed(data)
                self._stats["crc_errors"] += self._decoder.crc_errors - before[0]
                self._stats["junk_bytes"] += self._decoder.junk_bytes - before[1]
                for frame in frames:
                    self._on_frame(frame, now)
            if self._ready and not self._lost:
                if now - self._latest_rx > self.link_timeout_s:
                    self._mark_lost(f"no telemetry for {self.link_timeout_s:.1f} s")
                elif now - self._last_tx >= self.keepalive_s:
                    try:
                        self._send(p.T_PING)
                    except LinkLost:
                        return

    def _on_frame(self, frame: p.Frame, now: float) -> None:
        self._stats["rx_frames"] += 1
        self._stats["lost_frames"] += self._seq.see(frame.seq)
        try:
            msg = p.parse_message(frame)
        except ValueError:
            self._stats["bad_payloads"] += 1
            return
        with self._cond:
            if isinstance(msg, p.Telemetry):
                self._on_telemetry(msg, now)
            elif isinstance(msg, p.Ack):
                self._acks[msg.acked_seq] = msg
                while len(self._acks) > 64:
                    self._acks.popitem(last=False)
                if msg.result != p.R_OK:
                    self._stats["naks"] += 1
                sent = self._pings.pop(msg.acked_seq, None)
                if sent is not None and msg.acked_type == p.T_PING:
                    self._rtts.append(now - sent)
            elif isinstance(msg, p.Hello):
                self._hello = msg
                self._hello_count += 1
                if self._ready:
                    self._mark_lost_locked("the board restarted")
            elif isinstance(msg, p.Config):
                self._config = msg
            self._cond.notify_all()

    def _on_telemetry(self, tel: p.Telemetry, now: float) -> None:
        self._stats["telemetry_frames"] += 1
        if self._last_t_ms is not None and tel.t_ms < self._last_t_ms:
            if self._last_t_ms - tel.t_ms > 1 << 31:
                self._t_wraps += 1  # millis() wrapped after 49.7 days
            elif self._ready:
                self._mark_lost_locked("the board restarted (its clock went back)")
        self._last_t_ms = tel.t_ms
        if self._ready and tel.status & RigStatus.RESET_SEEN:
            self._mark_lost_locked("the board restarted")
        before = self._latest_tel
        if self._ready and before is not None and len(tel.wires) != len(before.wires):
            # A run's channel layout cannot change under it (the session's rows have a fixed width).
            self._mark_lost_locked(
                f"the board's telemetry changed from {len(before.wires)} to {len(tel.wires)} wires "
                "mid-run (was it reconfigured?): check the board, then reconnect"
            )
            return
        self._telemetry_seq += 1
        self._latest_tel = tel
        self._latest = self._to_sample(tel)
        self._latest_rx = now
        self._latest_id += 1
        self._history.append((now, tel))

    def _to_sample(self, tel: p.Telemetry) -> Sample:
        temps = []
        for w in tel.wires:
            t = w.temp_c
            temps.append(math.nan if w.status & _SENSOR_BITS else t)
        force = math.nan if tel.status & _FORCE_BAD else tel.force_mn / 1000.0
        t_s = (tel.t_ms + (self._t_wraps << 32)) / 1000.0
        return Sample(
            t_s=t_s,
            temps_c=tuple(temps),
            force_n=force,
            channel_status=tuple(w.status for w in tel.wires),
            status=tel.status,
            seq=self._telemetry_seq + self._seq.lost,
        )

    # ---- sending -------------------------------------------------------------------------------------

    def _send(self, type_: int, payload: bytes = b"") -> int:
        with self._tx_lock:
            if self._silent:
                return -1  # as if this process had died: the board hears nothing more
            ser = self._ser
            if ser is None or self._closed:
                raise LinkLost(f"the serial port {self.port} is closed: reconnect to the board")
            seq, frame = self._encoder.frame(type_, payload)
            try:
                ser.write(frame)
            except (serial.SerialException, OSError) as exc:
                self._mark_lost(f"cannot write to the port ({exc})")
                raise LinkLost(self._lost_message()) from exc
            now = time.monotonic()
            self._last_tx = now
            self._stats["tx_frames"] += 1
            if type_ == p.T_PING:
                with self._cond:
                    self._pings[seq] = now
                    if len(self._pings) > 64:
                        self._pings.pop(next(iter(self._pings)))
            return seq

    def _request(self, type_: int, payload: bytes = b"", *, what: str, timeout_s: float = 0.5) -> p.Ack:
        seq = self._send(type_, payload)
        with self._cond:
            ok = self._cond.wait_for(lambda: seq in self._acks or self._lost, timeout=timeout_s)
            self._check_lost_locked()
            if not ok:
                raise LinkLost(f"the board on {self.port} did not answer while {what}: check the cable and reconnect")
            ack = self._acks[seq]
        if ack.result != p.R_OK:
            raise RigError(
                f"the board refused {what} ({p.RESULT_NAMES.get(ack.result, ack.result)}): use a value inside its "
                "limits"
            )
        return ack

    # ---- link state ----------------------------------------------------------------------------------

    def _mark_lost(self, reason: str) -> None:
        with self._cond:
            self._mark_lost_locked(reason)

    def _mark_lost_locked(self, reason: str) -> None:
        if self._lost is None:
            self._lost = reason
            self._stats["links_lost"] += 1
        self._cond.notify_all()

    def _lost_message(self) -> str:
        return (
            f"lost the link to the board on {self.port} ({self._lost}): the firmware has switched the heaters off; "
            "check the USB cable and reconnect"
        )

    def _check_lost(self) -> None:
        with self._cond:
            self._check_lost_locked()

    def _check_lost_locked(self) -> None:
        if self._lost is not None:
            raise LinkLost(self._lost_message())
        if self._closed:
            raise LinkLost(f"the serial port {self.port} is closed: reconnect to the board")

    @property
    def link_ok(self) -> bool:
        return self._ready and self._lost is None and not self._closed

    # ---- the Rig protocol ----------------------------------------------------------------------------

    @property
    def n_channels(self) -> int:
        if self._latest_tel is not None:
            return len(self._latest_tel.wires)
        return self._hello.n_wires if self._hello else 0

    @property
    def info(self) -> RigInfo:
        hello = self._hello
        tel = self._latest_tel
        hx_found = bool(hello and hello.hx711_found) or bool(tel and not tel.status & RigStatus.FORCE_MISSING)
        details = {
            "protocol_version": hello.proto_version if hello else None,
            "max_wires": hello.max_wires if hello else None,
            "mcp9600_found": [hello.mcp9600_found(i) for i in range(hello.max_wires)] if hello else [],
            "hx711_found": hx_found,
            "reset_flags": hello.reset_flags if hello else None,
            "status_at_connect": self._connect_status,
            "usb_id": "{:04x}:{:04x}".format(*self.usb_id[:2]) if self.usb_id else None,
            # What the board found on each wire (stored with the session so a chip swap is visible later).
            "thermocouple_chips": [tel.chip_name(i) for i in range(len(tel.wires))] if tel else [],
            "chip_resets": list(tel.chip_resets) if tel else [],
            "i2c_recoveries": tel.i2c_recoveries if tel else None,
            "force_age_ms": tel.force_age_ms if tel else None,
            "force_flags": tel.force_flags if tel else None,
            "config": dataclasses.asdict(self._config) if self._config else None,
            "link": self.link_stats(),
        }
        return RigInfo(
            backend=self.backend,
            n_channels=self.n_channels,
            port=self.port,
            firmware_version=hello.fw_version if hello else None,
            details=details,
        )

    def read_sample(self) -> Sample:
        """The newest telemetry; waits at most one telemetry period for a frame newer than the last one returned."""
        with self._cond:
            self._check_lost_locked()
            if self._latest_id == self._returned_id:
                self._cond.wait_for(
                    lambda: self._latest_id != self._returned_id or self._lost, timeout=self.telemetry_period_s
                )
            self._check_lost_locked()
            sample = self._latest
            if sample is None:
                raise LinkLost(f"no telemetry from the board on {self.port} yet: reconnect")
            if time.monotonic() - self._latest_rx > self.stale_after_s:
                sample = dataclasses.replace(sample, status=sample.status | RigStatus.STALE)
                self._stats["stale_samples"] += 1
            self._returned_id = self._latest_id
            return sample

    def set_duties(self, duties: Sequence[float]) -> None:
        n = self.n_channels
        if len(duties) > n:
            raise ValueError(f"{len(duties)} duties for a rig with {n} channels")
        self._check_lost()
        values = [p.duty_to_wire(clamp_duty(d)) for d in duties] + [0] * (n - len(duties))
        self._send(p.T_SET_DUTY, p.set_duty_payload(values))

    def all_off(self) -> None:
        try:
            n = max(1, self.n_channels)
            self._send(p.T_SET_DUTY, p.set_duty_payload([0] * min(n, p.MAX_WIRES)))
        except Exception:  # noqa: BLE001 - all_off must never raise; the firmware watchdog is the backstop
            pass

    def close(self) -> None:
        if self._closed:
            return
        self._shutdown(heaters_off=True)

    def _shutdown(self, *, heaters_off: bool) -> None:
        if heaters_off and self._ser is not None:
            self.all_off()
            try:
                self._ser.flush()  # the zero duties must leave before the port closes
            except Exception:  # noqa: BLE001
                pass
        self._closed = True
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass
        with self._cond:
            self._ready = False
            self._cond.notify_all()

    def __enter__(self) -> SerialRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- beyond the Rig protocol ---------------------------------------------------------------------

    def reconnect(self, wait_s: float = 0.0) -> None:
        """Close whatever is left of the link and handshake again.

        The board is looked for by its USB id first (after a replug or a USB reset it can come back as another
        device, /dev/ttyACM1 for /dev/ttyACM0), waiting up to ``wait_s`` for it to reappear; then by a fresh
        search when the port was discovered; else the same name.
        """
        self._shutdown(heaters_off=True)
        self._closed = False
        deadline = time.monotonic() + wait_s
        while True:
            found = find_port_by_usb_id(self.usb_id) if self.usb_id else None
            if found is None and self._discovered:
                try:
                    found = discover_port()
                except RigError:
                    found = None
            if found is not None or time.monotonic() >= deadline:
                break
            time.sleep(0.1)
        if found is not None:
            self.port = found  # else keep the old name: the error from opening it says what to do
        self._stats["reconnects"] += 1
        try:
            self._start()
        except BaseException:
            self._closed = True
            raise

    def link_stats(self) -> dict:
        rtts = list(self._rtts)
        last_tel = self._latest_tel
        return {
            "rx_frames": self._stats["rx_frames"],
            "tx_frames": self._stats["tx_frames"],
            "telemetry_frames": self._stats["telemetry_frames"],
            "crc_errors": self._stats["crc_errors"],
            "lost_frames": self._stats["lost_frames"],
            "junk_bytes": self._stats["junk_bytes"],
            "bad_payloads": self._stats["bad_payloads"],
            "naks": self._stats["naks"],
            "stale_samples": self._stats["stale_samples"],
            "links_lost": self._stats["links_lost"],
            "reconnects": self._stats["reconnects"],
            "mcu_rx_crc_errors": last_tel.mcu_crc_errors if last_tel else 0,
            "mcu_tx_dropped": last_tel.tx_dropped if last_tel else 0,
            "quiet_recoveries": self._stats["quiet_recoveries"],
            "rtt_ms_last": round(rtts[-1] * 1000, 3) if rtts else None,
            "rtt_ms_mean": round(sum(rtts) / len(rtts) * 1000, 3) if rtts else None,
            "rtt_ms_max": round(max(rtts) * 1000, 3) if rtts else None,
            "link_lost_reason": self._lost,
        }

    def hold_transmission(self, on: bool) -> None:
        """Drills only: send nothing at all (no duties, no pings) while ``on``, as a host that died would."""
        self._silent = bool(on)

    def send_ping_nowait(self) -> None:
        """Drills only: one PING frame without waiting for its answer (the serial-flood drill sends thousands)."""
        self._send(p.T_PING)

    def ping(self, timeout_s: float = 0.5) -> float:
        """Round trip of one PING and its ACK, in seconds."""
        t0 = time.monotonic()
        self._request(p.T_PING, what="answering a ping", timeout_s=timeout_s)
        return time.monotonic() - t0

    def set_config(self, param: int, value: int | float) -> None:
        self._request(
            p.T_SET_CONFIG, p.set_config_payload(param, value), what=f"setting {_PARAM_NAMES.get(param, param)}={value}"
        )
        self._config = self._get_config()

    def set_load_cell(self, tare_counts: int | None = None, scale_n_per_count: float | None = None) -> None:
        """Store the load cell's tare and scale in the board's EEPROM."""
        if tare_counts is not None:
            self.set_config(p.P_HX_TARE, int(tare_counts))
        if scale_n_per_count is not None:
            self.set_config(p.P_HX_SCALE, float(scale_n_per_count))

    def tare(self, n_samples: int = 32, timeout_s: float | None = None) -> int:
        """Zero the load cell at the mean of ``n_samples`` fresh conversions (one reading would carry its noise
        into every later force); returns the tare in counts."""
        values = self.collect_force_counts(n_samples, timeout_s)
        tare = int(round(statistics.fmean(values)))
        self.set_load_cell(tare_counts=tare)
        return tare

    def collect_force_counts(self, n_samples: int, timeout_s: float | None = None) -> list[int]:
        """Raw HX711 counts of ``n_samples`` telemetry frames that each carry a fresh, usable conversion."""
        if n_samples < 1:
            raise ValueError("n_samples must be at least 1")
        period_ms = self.telemetry_period_s * 1000
        if timeout_s is None:
            timeout_s = 1.0 + 3 * n_samples * max(self.telemetry_period_s, 0.1)
        deadline = time.monotonic() + timeout_s
        values: list[int] = []
        seen = self._latest_id
        while len(values) < n_samples:
            with self._cond:
                self._check_lost_locked()
                left = deadline - time.monotonic()
                if left <= 0 or not self._cond.wait_for(lambda: self._latest_id != seen or self._lost, timeout=left):
                    raise RigError(
                        f"the load cell gave {len(values)} of {n_samples} usable readings in {timeout_s:.0f} s: "
                        "check the HX711 wiring and that nothing touches the cell"
                    )
                self._check_lost_locked()
                seen = self._latest_id
                tel = self._latest_tel
            if tel is None:
                continue
            # A conversion older than one period was already counted in the previous frame (v1 frames: no age).
            fresh = tel.force_age_ms is None or tel.force_age_ms < period_ms
            if fresh and not tel.status & (_FORCE_BAD | RigStatus.FORCE_SATURATED):
                values.append(tel.hx_raw)
        return values

    def clear_faults(self, release_temperature_latches: bool = False) -> None:
        """Clear the firmware's latched link faults (watchdog trip, heat expiry, reboot flag).

        The over-temperature and uncommanded-heat latches of cooled wires go too only with
        ``release_temperature_latches``: that is the operator's word, never the program's own decision.
        """
        payload = bytes([p.CLEAR_TEMP_LATCHES]) if release_temperature_latches else b""
        self._request(p.T_CLEAR_FAULT, payload, what="clearing faults")

    @property
    def config(self) -> p.Config | None:
        return self._config

    @property
    def hello(self) -> p.Hello | None:
        return self._hello

    def last_telemetry(self) -> p.Telemetry | None:
        return self._latest_tel

    def telemetry_history(self) -> list[tuple[float, p.Telemetry]]:
        """(host receive time, telemetry) of the recent frames, oldest first."""
        with self._cond:
            return list(self._history)


_PARAM_NAMES = {
    p.P_TELEM_PERIOD_MS: "telemetry period (ms)",
    p.P_WATCHDOG_MS: "watchdog time (ms)",
    p.P_CUTOFF_C16: "cut-off (1/16 degC)",
    p.P_STALE_MS: "stale limit (ms)",
    p.P_N_WIRES: "number of wires",
    p.P_HX_TARE: "load-cell tare (counts)",
    p.P_HX_SCALE: "load-cell scale (N/count)",
}
