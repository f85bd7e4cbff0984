"""The real firmware in simavr as a rig: build it (make), start the harness, talk to it like to a board.

The harness (firmware/harness/harness.c) bridges the emulated UART to a pseudo-terminal, emulates the
MCP9600s and the HX711, reads the heaters' duties back from the timer registers and closes the loop
with the paper's thermal model, in real time. The rig on top is the ordinary SerialRig, so the
emulated rig exercises exactly the code a real board does. The harness also takes fault injections
and reports what it saw (``stats()``), including the model's true wire temperature.

Faults (the drills build on these; each is a method of ``Harness``, see firmware/README.md for what the
firmware does about it): open/shorted/missing thermocouple, held reading, ``detach_thermocouple`` (reads room
temperature plus noise while the wire heats), ``set_chip`` (MCP9600 or MCP9601: different status bits),
``reset_chip`` (brown-out back to 18-bit defaults), ``set_sda_stuck``, ``set_hx_stuck_low``,
``set_hx_stuck_value``, ``set_hx_rate`` (10 or 80 Hz module), ``reset_board`` (with ``dtr_reset=True`` every
open of the port also resets the board into a bootloader window, as on a real Mega), ``overrun``.
"""

from __future__ import annotations

import collections
import fcntl
import json
import os
import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from .base import RigError, RigInfo
from .serial_rig import SerialRig

#: apt packages the emulated rig needs (installed by .ci/run).
APT_PACKAGES = "gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1 libelf-dev make"
#: The harness' load cell: offset and counts per newton (open_emulated_rig calibrates the firmware to these).
HX_OFFSET_COUNTS = 84000
HX_COUNTS_PER_N = 20000.0


def firmware_dir() -> Path:
    env = os.environ.get("SMATUI_FIRMWARE_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "firmware"


def toolchain_problem() -> str | None:
    """None when everything the emulated rig needs is installed, else what is missing."""
    missing = [tool for tool in ("make", "gcc", "avr-gcc", "avr-objcopy", "avr-size") if shutil.which(tool) is None]
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        missing.append("simavr headers")
    if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h").exists():
        missing.append("Arduino AVR core")
    return ", ".join(missing) or None


def ensure_built(fw_dir: Path | None = None) -> tuple[Path, Path]:
    """Build the firmware and the harness if needed; returns (elf, harness executable)."""
    fw_dir = fw_dir or firmware_dir()
    if not (fw_dir / "Makefile").exists():
        raise RigError(f"firmware sources not found in {fw_dir}: run from a smatui checkout or set SMATUI_FIRMWARE_DIR")
    problem = toolchain_problem()
    if problem:
        raise RigError(
            f"the emulated rig needs the AVR toolchain and simavr ({problem} missing): apt-get install {APT_PACKAGES}"
        )
    build = fw_dir / "build"
    build.mkdir(exist_ok=True)
    # One build at a time: tests, the TUI and benchmarks may all start an emulated rig at once.
    with open(build / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        res = subprocess.run(["make", "-C", str(fw_dir), "-s", "emulator"], capture_output=True, text=True)
    if res.returncode != 0:
        tail = " | ".join((res.stderr or res.stdout).strip().splitlines()[-3:])
        raise RigError(f"building the emulated rig failed ({tail}): run make -C firmware emulator to see why")
    return build / "smatui_fw.elf", build / "smatui_harness"


class Harness:
    """One running smatui_harness process."""

    def __init__(
        self,
        *,
        trace: str | os.PathLike | None = None,
        sensors: int = 4,
        hx711: bool = True,
        faults: tuple[str, ...] | list[str] = (),
        speed: float = 1.0,
        seed: int = 1,
        extra_args: tuple[str, ...] | list[str] = (),
        build: bool = True,
        mcp9601: tuple[int, ...] | list[int] = (),
        hx_rate_hz: int = 80,
        dtr_reset: bool = False,
        boot_ms: int = 1000,
    ) -> None:
        if build:
            self.elf, self.exe = ensure_built()
        else:
            b = firmware_dir() / "build"
            self.elf, self.exe = b / "smatui_fw.elf", b / "smatui_harness"
        self.trace = Path(trace) if trace else None
        args = [
            str(self.exe),
            "--elf",
            str(self.elf),
            "--speed",
            str(speed),
            "--sensors",
            str(sensors),
            "--seed",
            str(seed),
        ]
        args += ["--hx-offset", str(HX_OFFSET_COUNTS), "--hx-counts-per-n", str(HX_COUNTS_PER_N)]
        if self.trace:
            args += ["--trace", str(self.trace)]
        if not hx711:
            args.append("--no-hx711")
        for f in faults:
            args += ["--fault", f]
        if mcp9601:
            args += ["--mcp9601", str(sum(1 << w for w in mcp9601))]
        if hx_rate_hz != 80:
            args += ["--hx-rate", str(int(hx_rate_hz))]
        if dtr_reset:
            args += ["--dtr-reset", "--boot-ms", str(int(boot_ms))]
        self.dtr_reset = dtr_reset
        args += list(extra_args)
        self.args = args
        self._replies: queue.Queue[str] = queue.Queue()
        self._stderr: collections.deque[str] = collections.deque(maxlen=20)
        self._lock = threading.Lock()
        self.final_stats: dict | None = None  # what the harness reported as it exited
        self._last_stats: str | None = None
        self.pty: str | None = None
        # Own session: a Ctrl+C in the terminal reaches us, and we turn the heaters off before stopping it.
        self.proc = subprocess.Popen(
            args,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None and self.proc.stderr is not None  # PIPEs
        self._stdin, self._stdout, self._stderr_pipe = self.proc.stdin, self.proc.stdout, self.proc.stderr
        threading.Thread(target=self._read_stderr, daemon=True).start()
        first = self._stdout.readline()
        if not first.startswith("PTY "):
            self.proc.kill()
            self.proc.wait()
            why = " | ".join(self._stderr) or first.strip() or f"exit code {self.proc.returncode}"
            raise RigError(f"the firmware emulator did not start ({why}): run make -C firmware emulator and retry")
        self.pty = first.split(None, 1)[1].strip()
        self._stdout_thread = threading.Thread(target=self._read_stdout, daemon=True)
        self._stdout_thread.start()

    def _read_stdout(self) -> None:
        for line in self._stdout:
            line = line.rstrip("\n")
            if line.startswith("STATS "):
                self._last_stats = line[6:]
            if line.startswith(("OK", "ERR", "STATS ")):
                self._replies.put(line)

    def _read_stderr(self) -> None:
        for line in self._stderr_pipe:
            self._stderr.append(line.rstrip())

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def command(self, line: str, timeout_s: float = 2.0) -> str:
        with self._lock:
            if not self.running:
                raise RigError("the firmware emulator has stopped: open the emulated rig again")
            try:
                self._stdin.write(line + "\n")
                self._stdin.flush()
                reply = self._replies.get(timeout=timeout_s)
            except (BrokenPipeError, OSError, queue.Empty) as exc:
                raise RigError(f"the firmware emulator did not answer '{line}': open the emulated rig again") from exc
        if reply.startswith("ERR"):
            raise RigError(f"the firmware emulator refused '{line}': {reply[4:]}")
        return reply

    def stats(self) -> dict:
        """What the emulator sees: register-derived duties, model temperatures, loop cycles, host frames..."""
        return json.loads(self.command("stats")[6:])

    # Fault injection: what a technician could meet on the bench.
    def set_open_thermocouple(self, wire: int, on: bool = True) -> None:
        self.command(f"open {wire} {int(on)}")

    def set_shorted_thermocouple(self, wire: int, on: bool = True) -> None:
        self.command(f"short {wire} {int(on)}")

    def set_sensor_missing(self, wire: int, on: bool = True) -> None:
        self.command(f"missing {wire} {int(on)}")

    def hold_temperature(self, wire: int, temp_c: float | None) -> None:
        """Make the wire's MCP9600 report temp_c whatever the model says (None: back to the model)."""
        self.command(f"hold {wire} {'off' if temp_c is None else f'{temp_c:.3f}'}")

    def set_temperature(self, wire: int, temp_c: float) -> None:
        """Put the model wire at temp_c; it evolves from there."""
        self.command(f"temp {wire} {temp_c:.3f}")

    def true_temps_c(self) -> list[float]:
        """The model's real wire temperatures (what a detached thermocouple no longer sees)."""
        return list(self.stats()["temp_c"])

    def detach_thermocouple(self, wire: int, on: bool = True) -> None:
        """The junction comes off the wire: it reads room temperature plus noise, no status bit shows it."""
        self.command(f"detach {wire} {int(on)}")

    def set_chip(self, wire: int, model: str) -> None:
        """'MCP9600' or 'MCP9601' answers for this wire (its device ID and status bits follow)."""
        if model not in ("MCP9600", "MCP9601"):
            raise ValueError(f"unknown thermocouple chip {model!r}: use MCP9600 or MCP9601")
        self.command(f"chip {wire} {model[3:]}")

    def reset_chip(self, wire: int) -> None:
        """A silent reset (brown-out) of that wire's chip: back to 18-bit, 320 ms conversions."""
        self.command(f"chip_reset {wire} 1")

    def set_sda_stuck(self, on: bool = True) -> None:
        """A slave holds SDA low (it lost track mid-byte); it lets go after a few SCL clocks."""
        self.command(f"sda_stuck 0 {int(on)}")

    def set_hx_stuck_low(self, on: bool = True) -> None:
        """The HX711's DOUT is held low (unpowered chip, short): every poll looks like a zero-count conversion."""
        self.command(f"hx_stuck_low 0 {int(on)}")

    def set_hx_stuck_value(self, on: bool = True) -> None:
        """The HX711 repeats the same count."""
        self.command(f"hx_stuck_value 0 {int(on)}")

    def set_hx_rate(self, rate_hz: int) -> None:
        """10 or 80 samples/s (the RATE pin); the module settles again."""
        self.command(f"hx_rate 0 {int(rate_hz)}")

    def set_mosfet_stuck(self, wire: int, on: bool = True) -> None:
        """The wire's MOSFET conducts whatever its gate says (failed short): only the supply switch can stop it."""
        self.command(f"mosfet_stuck {wire} {int(on)}")

    def set_supply_scale(self, scale: float) -> None:
        """The heater supply's strength, 1 nominal: a weak supply heats every wire less for the same duty."""
        if not 0.0 <= scale <= 1.0:
            raise ValueError(f"supply scale {scale} is outside 0..1")
        self.command(f"supply_scale 0 {scale:.4f}")

    def set_tc_swap(self, wire: int, other: int | None = None) -> None:
        """Thermocouples ``wire`` and ``other`` read each other's wire (None: each its own again)."""
        self.command(f"tc_swap {wire} {wire if other is None else other}")

    def supply_on(self) -> bool:
        """Whether the supply's series switch (the firmware's master-enable pin) lets power through now."""
        return bool(self.stats()["supply_on"])

    def reset_board(self) -> None:
        """Reset the MCU now (every PWM off); with dtr_reset the bootloader window comes first."""
        self.command("board_reset 0 1")

    def overrun(self, duration_s: float) -> None:
        """For duration_s, every 4th byte from the host is lost in the UART (receive overrun)."""
        self.command(f"overrun 0 {int(duration_s * 1000)}")

    def stop(self, timeout_s: float = 3.0) -> None:
        if self.proc.poll() is None:
            try:
                with self._lock:
                    self._stdin.write("quit\n")
                    self._stdin.flush()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        self._stdout_thread.join(timeout=1.0)
        if self._last_stats and self.final_stats is None:
            self.final_stats = json.loads(self._last_stats)
        try:
            self._stdin.close()
        except Exception:  # noqa: BLE001
            pass


class EmulatedRig(SerialRig):
    """SerialRig on the harness' pseudo-terminal; closing it stops the harness."""

    backend = "emulated"

    def __init__(self, port: str, *, harness: Harness, **options) -> None:
        super().__init__(port, **options)
        self.harness = harness

    @classmethod
    def open_on(cls, harness: Harness, **options) -> EmulatedRig:
        assert harness.pty is not None  # a started harness has its pty
        rig = cls(harness.pty, harness=harness, **options)
        rig._start()
        return rig

    def true_temp_c(self, channel: int) -> float:
        """The emulator's real wire temperature (for drills: what the wire did, whatever the sensor said)."""
        return float(self.harness.stats()["temp_c"][channel])

    @property
    def info(self) -> RigInfo:
        info = super().info
        details = dict(info.details)
        details["emulator"] = {
            "elf": str(self.harness.elf),
            "trace": str(self.harness.trace) if self.harness.trace else None,
            "args": self.harness.args[1:],
        }
        try:
            if self.harness.running:
                st = self.harness.stats()
                details["emulator"].update(
                    {k: st[k] for k in ("t_s", "realtime_factor", "busy_cycles_mean", "busy_cycles_max")}
                )
        except RigError:
            pass
        return RigInfo(info.backend, info.n_channels, info.port, info.firmware_version, details)

    def close(self) -> None:
        try:
            super().close()
            # Let the zero duties reach the timer registers before the emulated board goes away, so the
            # harness' last word (final_stats, trace) shows the heaters off.
            deadline = time.monotonic() + 0.5
            while self.harness.running and time.monotonic() < deadline:
                if not any(self.harness.stats()["duty"]):
                    break
                time.sleep(0.01)
        except RigError:
            pass
        finally:
            self.harness.stop()


def open_emulated_rig(
    *,
    trace: str | os.PathLike | None = None,
    sensors: int = 4,
    hx711: bool = True,
    faults: tuple[str, ...] | list[str] = (),
    speed: float = 1.0,
    seed: int = 1,
    harness_args: tuple[str, ...] | list[str] = (),
    calibrate_load_cell: bool = True,
    build: bool = True,
    mcp9601: tuple[int, ...] | list[int] = (),
    hx_rate_hz: int = 80,
    dtr_reset: bool = False,
    boot_ms: int = 1000,
    **rig_options,
) -> EmulatedRig:
    """Build if needed, start the harness and connect to it.

    ``faults`` are harness faults present from power-up, e.g. ``["open:1", "missing:3"]``; later ones go through
    ``rig.harness``. ``mcp9601`` lists the wires with an MCP9601 (the rest have MCP9600s). With ``dtr_reset`` the
    board resets on every open and sits in a bootloader window of ``boot_ms`` first, like a real Mega, and the rig
    waits for its boot the way it does on a real board. ``rig_options`` are SerialRig options
    (telemetry_period_ms, watchdog_ms, cutoff_c, ...).
    """
    harness = Harness(
        trace=trace,
        sensors=sensors,
        hx711=hx711,
        faults=faults,
        speed=speed,
        seed=seed,
        extra_args=harness_args,
        build=build,
        mcp9601=mcp9601,
        hx_rate_hz=hx_rate_hz,
        dtr_reset=dtr_reset,
        boot_ms=boot_ms,
    )
    options: dict[str, Any] = {
        "boot_wait_s": 2.0 if dtr_reset else 0.0,
        "handshake_timeout_s": 5.0 + (boot_ms / 1000 if dtr_reset else 0),
    }
    if calibrate_load_cell:
        options["load_cell"] = (HX_OFFSET_COUNTS, 1.0 / HX_COUNTS_PER_N)
    options.update(rig_options)
    try:
        return EmulatedRig.open_on(harness, **options)
    except BaseException:
        harness.stop()
        raise
