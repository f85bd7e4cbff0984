"""The serial link to the board (protocol v2, firmware/PROTOCOL.md): frames in and out, telemetry to samples.

A background thread reads every frame, keeps the newest telemetry as a Sample, counts CRC errors and lost frames,
and pings the board whenever nothing else was sent for ``keepalive_s`` so the firmware's link watchdog stays fed
while the rig sits idle. When telemetry stops for ``link_timeout_s``, the port fails or the board reboots, the link
is lost: every later call raises LinkLost. ``serial_rig.SerialRig`` is the board behind it (handshake, the Rig
protocol); this class knows frames, not what they mean to a run.
"""

from __future__ import annotations

import collections
import math
import threading
import time

import serial

from . import protocol as p
from .base import ChannelStatus, LinkLost, RigError, RigStatus, Sample

SENSOR_BITS = ChannelStatus.TC_OPEN | ChannelStatus.TC_SHORT | ChannelStatus.TC_RANGE | ChannelStatus.SENSOR_MISSING
FORCE_BAD = RigStatus.FORCE_MISSING | RigStatus.FORCE_STUCK


class SerialLink:
    """A port, its reader thread, the frames sent and answered, and whether the link still holds."""

    def __init__(self, port: str, baudrate: int, telemetry_period_s: float, link_timeout_s: float, keepalive_s: float):
        self.port = port
        self.baudrate = baudrate
        self.telemetry_period_s = telemetry_period_s
        self.link_timeout_s = link_timeout_s
        self.keepalive_s = keepalive_s
        self._cond = threading.Condition()
        self._tx_lock = threading.Lock()
        self._ser: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._encoder = p.Encoder()
        self._decoder = p.FrameDecoder()
        self._seq = p.SeqTracker()
        self._stats: collections.Counter[str] = collections.Counter()
        self._rtts: collections.deque[float] = collections.deque(maxlen=256)
        self._history: collections.deque[tuple[float, p.Telemetry]] = collections.deque(maxlen=600)
        self._reset_link_state()

    def _open_port(self) -> None:
        """Open the port afresh and start the reader thread (the link state starts over)."""
        self._reset_link_state()
        self._seq.reset()
        self._decoder = p.FrameDecoder()
        try:
            self._ser = serial.Serial(self.port, self.baudrate, timeout=0.02, write_timeout=0.5)
        except (serial.SerialException, OSError) as exc:
            raise RigError(
                f"cannot open serial port {self.port} ({exc}): check the cable and that no other program uses it"
            ) from exc
        try:
            # Whatever a board said before we opened (a pty keeps it) is from before the reset the open causes: a
            # stale HELLO would make us talk into the bootloader.
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError):
            pass
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"smatui-serial-{self.port}", daemon=True)
        self._thread.start()

    def _close_port(self) -> None:
        """Stop the reader thread and close the port (sending nothing more)."""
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
            temps.append(math.nan if w.status & SENSOR_BITS else t)
        force = math.nan if tel.status & FORCE_BAD else tel.force_mn / 1000.0
        t_s = (tel.t_ms + (self._t_wraps << 32)) / 1000.0
        return Sample(
            t_s=t_s,
            temps_c=tuple(temps),
            force_n=force,
            channel_status=tuple(w.status for w in tel.wires),
            status=tel.status,
            seq=self._telemetry_seq + self._seq.lost,
        )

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

    def last_telemetry(self) -> p.Telemetry | None:
        return self._latest_tel

    def telemetry_history(self) -> list[tuple[float, p.Telemetry]]:
        """(host receive time, telemetry) of the recent frames, oldest first."""
        with self._cond:
            return list(self._history)
