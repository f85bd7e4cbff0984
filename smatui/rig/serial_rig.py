"""The real board (or the emulated one) over a serial port, speaking protocol v2 (firmware/PROTOCOL.md).

The link itself (the reader thread, frames, keepalive pings, a lost link) is ``serial_link.SerialLink``; finding
the board on USB is ``usb_boards``. Here: the handshake, the firmware's configuration and the Rig protocol. A ping
never keeps a heater on: only ``set_duties``, which the control loop sends every period, renews the firmware's
permission to heat, so a hung loop in a live process still ends with every heater off. The firmware protects the
wires by itself; this side only ever asks. Once the link is lost every call raises LinkLost; ``reconnect()`` brings
the live view back, finding the board by its USB id when it comes back under another device name.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence

from . import protocol as p
from .base import LinkLost, RigError, RigInfo, RigStatus, Sample, clamp_duty
from .serial_link import FORCE_BAD, SerialLink
from .usb_boards import MEGA_USB_IDS, discover_port, find_boards, find_port_by_usb_id, usb_id_of

__all__ = ["FW_PREFIX", "MEGA_USB_IDS", "SerialRig", "discover_port", "find_boards", "find_port_by_usb_id", "usb_id_of"]

FW_PREFIX = "smatui-fw "


class SerialRig(SerialLink):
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
        super().__init__(port, baudrate, telemetry_period_ms / 1000.0, link_timeout_s, keepalive_s)
        self._wanted_config: list[tuple[int, int | float]] = [
            (p.P_TELEM_PERIOD_MS, int(telemetry_period_ms)),
            (p.P_WATCHDOG_MS, int(watchdog_ms)),
        ]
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
        self.stale_after_s = stale_after_s if stale_after_s is not None else 2.5 * self.telemetry_period_s
        self._discovered = discovered

    # ---- opening -------------------------------------------------------------------------------------

    @classmethod
    def open(cls, port: str | None = None, **options) -> SerialRig:
        """Find (or take) the port, handshake, configure the firmware and start streaming."""
        discovered = port is None
        rig = cls(port or discover_port(), discovered=discovered, **options)
        rig._start()
        return rig

    def _start(self) -> None:
        self._open_port()
        self.usb_id = usb_id_of(self.port) or self.usb_id  # to find the board again under another name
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
            assert self._config is not None  # wait_for saw it, and the link was not lost
            return self._config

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
        self._close_port()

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
            if fresh and not tel.status & (FORCE_BAD | RigStatus.FORCE_SATURATED):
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


_PARAM_NAMES = {
    p.P_TELEM_PERIOD_MS: "telemetry period (ms)",
    p.P_WATCHDOG_MS: "watchdog time (ms)",
    p.P_CUTOFF_C16: "cut-off (1/16 degC)",
    p.P_STALE_MS: "stale limit (ms)",
    p.P_N_WIRES: "number of wires",
    p.P_HX_TARE: "load-cell tare (counts)",
    p.P_HX_SCALE: "load-cell scale (N/count)",
}
