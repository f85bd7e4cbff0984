"""The real board (or the emulated one) over a serial port, speaking protocol v1 (firmware/PROTOCOL.md).

A background thread reads every frame, keeps the newest telemetry as a Sample, counts CRC errors and
lost frames, and pings the board whenever nothing else was sent for ``keepalive_s`` so the firmware's
link watchdog stays fed while the rig sits idle (home screen). The firmware protects the wires by
itself; this side only ever asks. When telemetry stops for ``link_timeout_s``, the port fails or the
board reboots, every later call raises LinkLost; ``reconnect()`` brings the live view back.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import time
from typing import Sequence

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
_SENSOR_BITS = ChannelStatus.TC_OPEN | ChannelStatus.TC_SHORT | ChannelStatus.SENSOR_MISSING


def find_boards() -> list[tuple[str, str]]:
    """(device, description) of every USB serial port whose id is a Mega 2560 or a common clone."""
    found = []
    for port in list_ports.comports():
        if port.vid is not None and (port.vid, port.pid) in MEGA_USB_IDS:
            found.append((port.device, MEGA_USB_IDS[(port.vid, port.pid)]))
    return sorted(found)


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
            raise RigError(f"cannot open serial port {self.port} ({exc}): check the cable and that no other program uses it") from exc
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"smatui-serial-{self.port}", daemon=True)
        self._thread.start()
        try:
            self._handshake()
        except BaseException:
            self._shutdown(heaters_off=True)
            raise

    def _handshake(self) -> None:
        # A real Mega resets when the port opens; its bootloader must not see our bytes, so first wait for the
        # firmware's own boot HELLO, then ask (boards that did not reset answer the request).
        with self._cond:
            self._cond.wait_for(lambda: self._hello is not None or self._lost, timeout=self.boot_wait_s)
        deadline = time.monotonic() + self.handshake_timeout_s
        while True:
            self._check_lost()
            seen = self._hello_count
            self._send(p.T_HELLO_REQ)
            with self._cond:
                got = self._cond.wait_for(lambda: self._hello_count > seen or self._lost, timeout=0.3)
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
                f"{FW_PREFIX.strip()} with protocol v{p.PROTO_VERSION}: flash it (make -C firmware flash PORT={self.port})"
            )
        for param, value in self._wanted_config:
            self._request(p.T_SET_CONFIG, p.set_config_payload(param, value), what=f"setting {_PARAM_NAMES[param]}={value}")
        # What the board had latched before we came (a watchdog trip left by a previous host, a reboot): kept for
        # the session record, then cleared. Telemetry arriving after the new period took effect tells.
        with self._cond:
            self._cond.wait_for(lambda: self._latest_tel is not None or self._lost, timeout=0.5 + 2 * self.telemetry_period_s)
            if self._latest_tel is not None:
                self._connect_status = self._latest_tel.status
        self._request(p.T_CLEAR_FAULT, what="clearing faults")
        self._config = self._get_config()
        with self._cond:
            self._ready = True
            self._last_tx = 0.0
            self._latest_rx = self._latest_rx or time.monotonic()  # silence is measured from here at the latest
            first = self._latest_id
            got = self._cond.wait_for(lambda: self._latest_id > first or self._lost, timeout=1.0 + 3 * self.telemetry_period_s)
        self._check_lost()
        if not got:
            raise RigError(f"the board on {self.port} answers but sends no telemetry: reset it and try again")

    def _get_config(self) -> p.Config:
        with self._cond:
            self._config = None
        self._send(p.T_GET_CONFIG)
        with self._cond:
            if not self._cond.wait_for(lambda: self._config is not None or self._lost, timeout=0.5) or self._lost:
                raise LinkLost(f"the board on {self.port} did not send its configuration: check the cable and reconnect")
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
            self._mark_lost_locked(f"the board's telemetry changed from {len(before.wires)} to {len(tel.wires)} wires "
                                   "mid-run (was it reconfigured?): check the board, then reconnect")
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
        force = math.nan if tel.status & RigStatus.FORCE_MISSING else tel.force_mn / 1000.0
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
            raise RigError(f"the board refused {what} ({p.RESULT_NAMES.get(ack.result, ack.result)}): use a value inside its limits")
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
                self._cond.wait_for(lambda: self._latest_id != self._returned_id or self._lost, timeout=self.telemetry_period_s)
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

    def reconnect(self) -> None:
        """Close whatever is left of the link and handshake again (same port, or a fresh search if it vanished)."""
        self._shutdown(heaters_off=True)
        self._closed = False
        if self._discovered:
            try:
                self.port = discover_port()
            except RigError:
                pass  # keep the old name: the error from opening it says what to do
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
            "rtt_ms_last": round(rtts[-1] * 1000, 3) if rtts else None,
            "rtt_ms_mean": round(sum(rtts) / len(rtts) * 1000, 3) if rtts else None,
            "rtt_ms_max": round(max(rtts) * 1000, 3) if rtts else None,
            "link_lost_reason": self._lost,
        }

    def ping(self, timeout_s: float = 0.5) -> float:
        """Round trip of one PING and its ACK, in seconds."""
        t0 = time.monotonic()
        self._request(p.T_PING, what="answering a ping", timeout_s=timeout_s)
        return time.monotonic() - t0

    def set_config(self, param: int, value: int | float) -> None:
        self._request(p.T_SET_CONFIG, p.set_config_payload(param, value), what=f"setting {_PARAM_NAMES.get(param, param)}={value}")
        self._config = self._get_config()

    def set_load_cell(self, tare_counts: int | None = None, scale_n_per_count: float | None = None) -> None:
        """Store the load cell's tare and scale in the board's EEPROM."""
        if tare_counts is not None:
            self.set_config(p.P_HX_TARE, int(tare_counts))
        if scale_n_per_count is not None:
            self.set_config(p.P_HX_SCALE, float(scale_n_per_count))

    def tare(self) -> int:
        """Zero the load cell at its present reading; returns the tare in counts."""
        tel = self._latest_tel
        if tel is None:
            raise LinkLost(f"no telemetry from the board on {self.port} yet: reconnect")
        self.set_load_cell(tare_counts=tel.hx_raw)
        return tel.hx_raw

    def clear_faults(self) -> None:
        """Clear the firmware's latched faults (watchdog trip; over-temperature once cooled)."""
        self._request(p.T_CLEAR_FAULT, what="clearing faults")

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
