"""The simulated rig: wires of ``plant.WirePlant`` behind the Rig protocol, following the loop's clock.

It behaves like the board: samples carry the rig's timestamp and status bits, temperatures arrive
quantised and noisy, and the heat permission lapses when no duty command has come for ``watchdog_s``
(as the firmware does: only ``set_duties`` renews it; reading samples, like the serial rig's pings,
does not). Faults can be injected (``sim_faults.Fault``, the same set the emulator has where a simulation
can mean it).

A serial flood is drilled on the emulated rig. ``true_temp_c`` is the plant's real wire temperature.
"""

from __future__ import annotations

import hashlib
import math
import random
import threading
from collections.abc import Sequence
from dataclasses import asdict, fields
from typing import ClassVar, cast

import numpy as np
from mypy_extensions import mypyc_attr

from ..core.clock import Clock, VirtualClock
from ..core.limits import FIRMWARE_CUTOFF_C
from ..core.model import ThermalModel
from .base import ChannelStatus, LinkLost, RigError, RigInfo, RigStatus, Sample, clamp_duty
from .board_watch import BoardHeatWatch
from .plant import LiftLoad, LiftParams, PlantParams, WirePlant, draw_bundle
from .sim_faults import Fault

_OPEN_KINDS = ("open_tc", "tc_open")
DETACHED_NOISE_C = 0.25  # what a loose junction reads around room temperature

# Status bits as plain ints for the per-sample hot path.
_TC_OPEN_OFF = int(ChannelStatus.TC_OPEN | ChannelStatus.HEATER_DISABLED)
_SENSOR_MISSING_OFF = int(ChannelStatus.SENSOR_MISSING | ChannelStatus.HEATER_DISABLED)
_FORCE_SATURATED = int(RigStatus.FORCE_SATURATED)
_FORCE_STUCK_MISSING = int(RigStatus.FORCE_STUCK | RigStatus.FORCE_MISSING)
_WATCHDOG_HEAT_EXPIRED = int(RigStatus.WATCHDOG_TRIPPED | RigStatus.HEAT_EXPIRED)
_UNCOMMANDED_OFF = int(ChannelStatus.UNCOMMANDED_HEAT | ChannelStatus.HEATER_DISABLED)
_SUPPLY_OFF = int(RigStatus.SUPPLY_OFF)
_OVERTEMP_OFF = int(ChannelStatus.OVERTEMP_CUTOFF | ChannelStatus.HEATER_DISABLED)
# Quantising a reading to the converter's step, as round(x / step) * step does, without a call: adding and
# taking away 1.5 * 2**52 leaves x rounded half-to-even to an integer (the float grid there is 1 apart), exactly
# for |x| < 2**51 steps (a reading of 1e14 degC); tests/rig/test_sim_speed_paths.py holds it to round().
ROUND_MAGIC = 6755399441055744.0


def _readings(values: list[float], z: list[float], noise: float, step: float) -> tuple[float, ...]:
    """Each value plus ``noise`` times its normal, quantised to ``step`` (round half to even): the thermocouple
    amplifiers' readings."""
    magic = ROUND_MAGIC
    return tuple([((v + zi * noise) / step + magic - magic) * step for v, zi in zip(values, z)])


_new_object = object.__new__
_SAMPLE_SETTERS = tuple(Sample.__dict__[f.name].__set__ for f in fields(Sample))


def new_sample(
    t_s: float, temps_c: tuple[float, ...], force_n: float, channel_status: tuple[int, ...], status: int, seq: int
) -> Sample:
    """``Sample(...)`` for the once-a-period read: the same frozen object, built for half the cost (here, in the
    compiled hot path, so that the read calls it natively).

    A frozen dataclass' ``__init__`` goes through ``object.__setattr__`` for every field; the slot
    descriptors set the same fields directly (tests/rig/test_sim_speed_paths.py compares the two).
    """
    s = _new_object(Sample)
    set_t, set_temps, set_force, set_channel, set_status, set_seq = _SAMPLE_SETTERS
    set_t(s, t_s)
    set_temps(s, temps_c)
    set_force(s, force_n)
    set_channel(s, channel_status)
    set_status(s, status)
    set_seq(s, seq)
    return s


#: The linear model fitted to the default plant by ``smatui calibrate --rig sim --json`` (10 min, seed 0,
#: output-error fit: T_amb 31.2 degC, alpha1 -0.0634 /s, alpha2 41.4 degC/s). The supervisor uses it on the
#: simulated rig until the technician calibrates a bundle; tests/control/test_calibration.py checks it still fits.
SIM_NOMINAL_MODEL = ThermalModel(a1=0.9873248, a2=8.279772, a3=0.395289, dt_s=0.2)


class SensorNoise:
    """The rig's sensor noise: one stream of standard normals, drawn from numpy in blocks, and the spikes.

    Drawing a few thousand normals at once and handing them out from a list costs a fraction of one
    ``random.gauss`` call per value, and every period takes one per thermocouple and one for the load cell.
    The stream is a fixed sequence whatever the reads take at a time (what a block leaves over is kept), so the
    plain path (one value per reading) and the fast path (a sample's worth at once) see the same numbers.
    Spikes come with probability ``spike_prob`` per read, independently: the number of reads to the next one
    is drawn (geometric) instead of one uniform per read.
    """

    BLOCK: ClassVar[int] = 4096

    def __init__(self, seed_material: str, spike_prob: float) -> None:
        # A string seed (the bundle's name in it) hashed to the generator's entropy: the same stream for it.
        entropy = int.from_bytes(hashlib.sha256(seed_material.encode()).digest(), "big")
        self._gen = np.random.Generator(np.random.PCG64(entropy))
        self._buf: list[float] = []
        self._pos = 0
        self._spike_prob = spike_prob
        self.reads_to_spike = self._gap()

    def normals(self, k: int) -> list[float]:
        """The next ``k`` standard normals of the stream."""
        pos = self._pos
        end = pos + k
        if end > len(self._buf):
            self._buf = self._buf[pos:] + self._gen.standard_normal(max(k, self.BLOCK)).tolist()
            pos, end = 0, k
        self._pos = end
        return self._buf[pos:end]

    def spike(self, spike_n: float) -> float:
        """The spike due at this read (call when ``reads_to_spike`` has counted down to 0): its signed size."""
        self.reads_to_spike = self._gap()
        sign, u = self._gen.random(2).tolist()
        return (-1.0 if sign < 0.5 else 1.0) * spike_n * (0.5 + u)

    def _gap(self) -> float:
        p = self._spike_prob
        if p <= 0.0:
            return math.inf
        return int(self._gen.geometric(p)) if p < 1.0 else 1


# Compiled by mypyc where the install could (see smatui/core/hot_path.py); test rigs and lab scripts still subclass it.
@mypyc_attr(allow_interpreted_subclasses=True)
class SimulatedRig:
    def __init__(
        self,
        clock: Clock | None = None,
        seed: int = 0,
        n_channels: int = 4,
        params: PlantParams | None = None,
        faults: Sequence[Fault] = (),
        watchdog_s: float = 0.5,
        heater_map: Sequence[int] | None = None,
        bundle_key: str | None = None,
        lift: LiftParams | None = None,
        draw_seed: int | None = None,
        load_offset_n: float = 0.0,
    ) -> None:
        self.clock = clock if clock is not None else VirtualClock()
        self.params = params or PlantParams()
        self.seed = seed
        # Sensor noise and spikes: their own stream per bundle, so two trials never share a noise pattern.
        self._noise = SensorNoise(
            f"noise-{seed}" if bundle_key is None else f"noise-{seed}-{bundle_key}", self.params.spike_prob
        )
        # Each physical bundle (bundle_key) draws its own properties from the spread; ``draw_seed`` picks
        # another draw for the same names (the demo's --seed), None keeps the draws bundles always had.
        self.draw_seed = draw_seed
        bundle_rng = self._bundle_rng(bundle_key if bundle_key is not None else seed)
        self.wires = [
            WirePlant(self.params, draw_bundle(self.params, bundle_rng), random.Random(f"wire-{seed}-{i}"))
            for i in range(n_channels)
        ]
        self._duties = [0.0] * n_channels
        self._no_flags = (0,) * n_channels
        # heater_map[i] is the wire that duty channel i actually heats: a miswired bundle for the hot-swap checks.
        self.heater_map = list(heater_map) if heater_map is not None else list(range(n_channels))
        if sorted(self.heater_map) != list(range(n_channels)):
            raise ValueError("heater_map must be a permutation of the channels")
        self._identity_map = self.heater_map == list(range(n_channels))
        self._t = self.clock.now()
        self._last_command_t = self._t
        self.watchdog_s = watchdog_s
        self._watchdog_tripped = False
        self.faults = list(faults)
        self._bundle_key = bundle_key
        # In the lift the limb moves freely: no force plate, the tip travels instead.
        self.lift = LiftLoad(lift) if lift is not None else None
        self._stuck: dict[int, float] = {}
        # The board's uncommanded-heat watch and supply cut (only while a MOSFET fault is injected, or it is cut).
        self._board_watch = BoardHeatWatch(n_channels, self._t)
        self._supply_cut = False
        self._last_temps: tuple[float, ...] = ()
        self._reset_handled: set[int] = set()  # id() of board_reset faults already applied
        self._rebooted = False  # a board reset happened: LinkLost until reconnect()
        self._seq = 0
        # The load cell's zero: what it reads with the limb unloaded before a tare (drift, the foot's preload), and
        # the tare that takes it away again (``tare``), kept for the life of this object as the board keeps its own.
        self.load_offset_n = float(load_offset_n)
        self.tare_n = 0.0
        self._force_zero_n = self.load_offset_n
        self.closed = False
        # The host's loop watchdog may call all_off from its own thread: one thread at a time moves the plant.
        self._lock = threading.RLock()
        self._info = RigInfo(
            backend="sim",
            n_channels=n_channels,
            details={
                "seed": seed,
                "bundle_key": bundle_key,
                "draw_seed": draw_seed,
                "plant": asdict(self.params),
                "watchdog_s": watchdog_s,
                "load": "lift" if lift is not None else "blocked",
                "lift": asdict(lift) if lift is not None else None,
            },
        )

    @property
    def info(self) -> RigInfo:
        return self._info

    def read_sample(self) -> Sample:
        with self._lock:
            if self.faults or self._rebooted:
                return self._read_sample_faulted()
            # Hot path: every period, in this one frame. One block of the noise stream per sample, the status
            # bits are plain ints, nothing is looked up twice, and each wire is advanced, read and weighed in one
            # pass (the wires are independent, so this is _advance_plain's order of arithmetic for each).
            now = self.clock.now()
            lift = self.lift
            if lift is not None or not self._identity_map or now - self._last_command_t > self.watchdog_s:
                self._advance_plain(now)  # the lift, a miswired bundle or a lapsed heat permission: the full path
            dt = now - self._t
            p = self.params
            wires = self.wires
            noise_src = self._noise
            z = noise_src.normals(len(wires) + 1)  # one per thermocouple, then the load cell's
            noise, step = p.tc_noise_c, p.tc_step_c
            tcs = []
            force = 0.0
            for w, u in zip(wires, self._duties):
                if dt > 0 and (u != 0.0 or not w.at_rest):
                    w.advance(u, dt)
                tcs.append(w.state.tc_c)
                # A wire at rest has xi = 0 and adds exactly 0.0: leaving it out changes no bit of the sum
                # (added left to right from 0.0, as sum() does). In the lift the limb presses on nothing.
                if lift is None and not w.at_rest:
                    force += w.force_n()
            if dt > 0:
                self._t = now
            temps = _readings(tcs, z, noise, step)
            force += z[-1] * p.force_noise_n
            if self._force_zero_n != 0.0:  # untared offset (0.0 adds nothing: leaving it out keeps every bit)
                force += self._force_zero_n
            noise_src.reads_to_spike -= 1
            if not noise_src.reads_to_spike:
                force += noise_src.spike(p.spike_n)
            status = 0
            full = p.force_full_scale_n
            if force >= full or -force >= full:  # abs(force) >= full, without the call
                force = math.copysign(full, force if force else 1.0)
                status = _FORCE_SATURATED
            if self._watchdog_tripped:
                status |= _WATCHDOG_HEAT_EXPIRED
            self._seq += 1
            return new_sample(self._t, temps, force, self._no_flags, status, self._seq)

    def _read_sample_faulted(self) -> Sample:
        # With injected faults (or after a board reset): the plain code, one draw per reading.
        self._advance_to(self.clock.now())
        self._check_link()
        p = self.params
        wires = self.wires
        temps_l, flags_l = [], []
        bus_stuck = self._active("i2c_stuck") is not None
        noise_src = self._noise
        for i in range(len(wires)):
            # One normal per thermocouple whatever it reads: without an active fault, the fast path's numbers.
            (z,) = noise_src.normals(1)
            if self._active("detached_tc", i) is not None:
                reading = p.t_room_c + z * DETACHED_NOISE_C
            else:
                tc = wires[self._tc_wire(i)].state.tc_c
                if self._active("tc_reversed", i) is not None:
                    tc = 2.0 * p.t_room_c - tc
                reading = tc + z * p.tc_noise_c
            reading = round(reading / p.tc_step_c) * p.tc_step_c
            flag = 0
            if bus_stuck:
                reading, flag = math.nan, _SENSOR_MISSING_OFF
            elif self._open(i):
                reading, flag = math.nan, _TC_OPEN_OFF
            elif self._active("stuck", i) is not None:
                reading = self._stuck.setdefault(i, reading)
            temps_l.append(reading)
            flags_l.append(flag)
        temps, flags = tuple(temps_l), self._watch_uncommanded(tuple(temps_l), flags_l)
        (z,) = noise_src.normals(1)
        force = self._wire_force() if self.lift is None else 0.0
        force += z * p.force_noise_n
        if self._force_zero_n != 0.0:
            force += self._force_zero_n
        noise_src.reads_to_spike -= 1
        if not noise_src.reads_to_spike:
            force += noise_src.spike(p.spike_n)
        status = 0
        full = p.force_full_scale_n
        if self._active("load_cell_stuck") is not None:
            force = math.nan
            status |= _FORCE_STUCK_MISSING
        elif self._active("force_saturation") is not None or abs(force) >= full:
            force = math.copysign(full, force if force else 1.0)
            status |= _FORCE_SATURATED
        if self._watchdog_tripped:
            status |= _WATCHDOG_HEAT_EXPIRED
        if self._supply_cut:
            status |= _SUPPLY_OFF
        self._seq += 1
        return Sample(self._t, temps, force, flags, status, self._seq)

    def _watch_uncommanded(self, temps: tuple[float, ...], flags: list[int]) -> tuple[int, ...]:
        """The board's watch (a MOSFET fault): heat with the duty at 0, or a wire at the cut-off, cuts the supply."""
        if self._active("mosfet_stuck") is not None or self._supply_cut:
            self._last_temps, watch = temps, self._board_watch
            hot = [i for i, t in enumerate(temps) if t >= FIRMWARE_CUTOFF_C]
            if watch.update(self._t, self._commanded_applied(), temps) or hot:
                self._supply_cut = True
            for i in hot:
                flags[i] |= _OVERTEMP_OFF
            for i, latched in enumerate(watch.latched):
                if latched:
                    flags[i] |= _UNCOMMANDED_OFF
        return tuple(flags)

    def set_duties(self, duties: Sequence[float]) -> None:
        with self._lock:  # every period: one frame, and no comprehension unless a duty needs clamping
            if self.faults or self._rebooted:
                self._advance_to(self.clock.now())
                self._check_link()
            else:
                now = self.clock.now()
                if now != self._t:  # right after a read no time has passed: nothing to advance
                    self._advance_plain(now)
            if len(duties) != len(self.wires):
                raise ValueError(f"expected {len(self.wires)} duties, got {len(duties)}")
            # A list equal to the duties in force (most periods: the whole cool-down, a steady heating) leaves them
            # as they are: they were checked when they came, and equal values are the same duties (NaN never
            # compares equal). Otherwise floats already in [0, 1] pass as they are and anything else goes
            # through clamp_duty (NaN fails the test). The rig keeps its own list either way.
            if duties.__class__ is not list or duties != self._duties:
                # Typed object: compiled, an item typed float would be unboxed and its own class (a numpy float,
                # an int) lost before the test.
                checked: list[object] = list(duties)
                for d in checked:
                    if d.__class__ is not float or not 0.0 <= d <= 1.0:  # type: ignore[operator]
                        checked = [
                            d if d.__class__ is float and 0.0 <= d <= 1.0 else clamp_duty(d)  # type: ignore[operator,arg-type]
                            for d in checked
                        ]
                        break
                self._duties = cast("list[float]", checked)
            self._last_command_t = self._t
            self._watchdog_tripped = False

    def all_off(self) -> None:
        # The plant's own MOSFETs: always reachable in simulation, even when the "link" is down. The plant first
        # catches up with the clock, so heat applied until now (say, during a stalled loop) is not lost.
        with self._lock:
            try:
                self._advance_to(self.clock.now())
            finally:
                self._duties = [0.0] * len(self.wires)

    def close(self) -> None:
        self.all_off()
        self.closed = True

    @property
    def applied_duties(self) -> tuple[float, ...]:
        """What the heaters are actually doing (after the watchdog and the sensor rules), for tests and the
        session record."""
        return tuple(self._wire_duties_applied())

    def true_temp_c(self, channel: int) -> float:
        """The plant's real temperature of the wire behind ``channel`` (whatever its thermocouple says)."""
        with self._lock:
            self._advance_to(self.clock.now())
            return self.wires[self.heater_map[channel]].state.temp_c

    def reconnect(self) -> None:
        """Like SerialRig.reconnect after a board reset: the link is back, every heater still off."""
        self._rebooted = False
        self._duties = [0.0] * len(self.wires)

    def _check_link(self) -> None:
        if self._active("lost_link") is not None:
            raise LinkLost("simulated link lost: check the USB cable, then reconnect the rig")
        if self._rebooted:
            raise LinkLost("the simulated board restarted (its heaters are off): reconnect the rig")

    def _open(self, channel: int) -> bool:
        return any(self._active(kind, channel) is not None for kind in _OPEN_KINDS)

    def true_state(self) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
        """(rig time, the heaters' real duties, the wires' real temperatures) now: what a drill watches."""
        with self._lock:
            self._advance_to(self.clock.now())
            temps = tuple(self.wires[self.heater_map[c]].state.temp_c for c in range(len(self.wires)))
            return self._t, tuple(self._wire_duties_applied()), temps

    def set_load_offset(self, offset_n: float) -> None:
        """What the untared load cell reads with nothing on it (a drifted zero, a new bundle's preload)."""
        self.load_offset_n = float(offset_n)
        self._force_zero_n = self.load_offset_n - self.tare_n

    def tare(self, n_samples: int = 32, timeout_s: float | None = None) -> float:
        """Zero the load cell at the mean of ``n_samples`` fresh readings, as ``SerialRig.tare`` does on the board;
        returns the tare in newtons (what the untared cell read). Kept for the life of this rig object.

        Saturated or missing readings do not count; fewer than ``n_samples`` usable ones raise RigError.
        ``timeout_s`` is accepted for the same call as the board's (the simulation never waits).
        """
        if n_samples < 1:
            raise ValueError("n_samples must be at least 1")
        raw: list[float] = []
        for _ in range(3 * n_samples):
            s = self.read_sample()
            if math.isfinite(s.force_n) and not s.status & (_FORCE_SATURATED | _FORCE_STUCK_MISSING):
                raw.append(s.force_n + self.tare_n)  # what the cell reads without the present tare
                if len(raw) == n_samples:
                    break
        if len(raw) < n_samples:
            raise RigError(
                f"the load cell gave {len(raw)} of {n_samples} usable readings: check the HX711 wiring and that "
                "nothing touches the cell"
            )
        self.tare_n = sum(raw) / len(raw)
        self._force_zero_n = self.load_offset_n - self.tare_n
        return self.tare_n

    def inject(self, fault: Fault) -> None:
        self.faults.append(fault)

    def clear_faults(self, release_temperature_latches: bool = False) -> None:
        """Like the board's CLEAR_FAULT: reset the latched watchdog trip. Injected faults stay.

        With ``release_temperature_latches`` (the operator's acknowledgement) the uncommanded-heat latches of the
        wires back near their reading before the rise are released, and the supply with the last of them.
        """
        self._watchdog_tripped = False
        if release_temperature_latches and self._supply_cut:
            self._board_watch.release(self._t, self._last_temps)
            self._supply_cut = any(self._board_watch.latched)

    def remove_injected_faults(self) -> None:
        self._board_watch, self._supply_cut = BoardHeatWatch(len(self.wires), self._t), False
        self.faults.clear()
        self._stuck.clear()
        self._reset_handled.clear()

    def tip_mm(self) -> tuple[float, float]:
        """Tip displacement (dx, dy) in mm during the lift (what the camera sees); (0, 0) in the blocked test."""
        self._advance_to(self.clock.now())
        return self.lift.tip_mm() if self.lift is not None else (0.0, 0.0)

    def swap_bundle(self, bundle_key: str, state: list[dict] | None = None) -> None:
        """The hot swap in simulation: the wires of bundle ``bundle_key`` (fresh, or aged as ``state`` says).

        Loading the bundle that is already in keeps its thermal state: nothing was swapped.
        """
        if bundle_key == self._bundle_key:
            return
        self._advance_to(self.clock.now())
        bundle_rng = self._bundle_rng(bundle_key)
        self.wires = [
            WirePlant(self.params, draw_bundle(self.params, bundle_rng), random.Random(f"wire-{bundle_key}-{i}"))
            for i in range(len(self.wires))
        ]
        if state:
            self.restore_bundle_state(state)
        self._bundle_key = bundle_key
        self._info.details["bundle_key"] = bundle_key

    def _bundle_rng(self, key) -> random.Random:
        return random.Random(f"bundle-{key}" if self.draw_seed is None else f"bundle-{self.draw_seed}-{key}")

    def export_bundle_state(self) -> list[dict]:
        return [w.export_state() for w in self.wires]

    def restore_bundle_state(self, state: list[dict]) -> None:
        for wire, st in zip(self.wires, state):
            wire.restore_state(st)

    def _wire_force(self) -> float:
        # A wire at rest has xi = 0 and adds exactly 0.0: leaving it out changes no bit of the sum.
        return sum([w.force_n() for w in self.wires if not w.at_rest])

    def nominal_model(self, channel: int = 0) -> ThermalModel:
        return SIM_NOMINAL_MODEL

    def _active(self, kind: str, channel: int | None = None) -> Fault | None:
        if not self.faults:
            return None
        for f in self.faults:
            if f.kind == kind and self._t >= f.at_s and (channel is None or f.channel == channel):
                if f.duration_s is None or self._t < f.at_s + f.duration_s:
                    return f
        return None

    def _advance_to(self, t_s: float) -> None:
        if self.faults:
            t_reset = self._apply_board_resets(t_s)
            if t_reset is not None:
                self._advance_plain(t_reset)
                self._duties = [0.0] * len(self.wires)  # the board restarts with every PWM at 0
                self._rebooted = True
        self._advance_plain(t_s)
        if self.faults and (self._supply_cut or self._active("mosfet_stuck") is not None):
            self._board_tick()

    def _board_tick(self) -> None:
        """The board watches its wires whether or not the host reads them: the cut-off and the uncommanded-heat
        latch act between the host's reads too (on the junctions' noise-free temperatures)."""
        temps = []
        for i in range(len(self.wires)):
            tc = self.wires[self._tc_wire(i)].state.tc_c
            temps.append(2.0 * self.params.t_room_c - tc if self._active("tc_reversed", i) is not None else tc)
        if self._board_watch.update(self._t, self._commanded_applied(), temps) or max(temps) >= FIRMWARE_CUTOFF_C:
            self._supply_cut = True

    def _advance_plain(self, t_s: float) -> None:
        dt = t_s - self._t
        if dt <= 0:
            return
        # The board's link watchdog: no command for watchdog_s -> every heater off.
        if t_s - self._last_command_t > self.watchdog_s and any(self._duties):
            split = self._last_command_t + self.watchdog_s - self._t
            if split > 0:
                for w, u in zip(self.wires, self._wire_duties()):
                    w.advance(u, split)
                self._t += split
                dt = t_s - self._t
            self._duties = [0.0] * len(self.wires)
            self._watchdog_tripped = True
        duties = self._duties if self._identity_map and not self.faults else self._wire_duties()
        for w, u in zip(self.wires, duties):
            if u != 0.0 or not w.at_rest:
                w.advance(u, dt)
        if self.lift is not None:
            self.lift.advance(self._wire_force(), dt)
        self._t = t_s

    def _wire_duties_applied(self) -> list[float]:
        """Per channel what the heater does: a stuck MOSFET at full power until the supply is cut."""
        duties = self._commanded_applied()
        if self._supply_cut:
            return [0.0] * len(duties)
        if self.faults and self._active("mosfet_stuck") is not None:
            return [1.0 if self._active("mosfet_stuck", i) is not None else d for i, d in enumerate(duties)]
        return duties

    def _commanded_applied(self) -> list[float]:
        """Per channel: the firmware switches off a wire whose sensor is open or missing, and every wire on reset."""
        if not self.faults:
            return self._duties
        if self._active("i2c_stuck") is not None:
            return [0.0] * len(self._duties)
        return [0.0 if self._open(i) else d for i, d in enumerate(self._duties)]

    def _tc_wire(self, channel: int) -> int:
        """The wire whose temperature thermocouple ``channel`` reads (another one when they are swapped)."""
        for f in self.faults:
            if f.kind == "tc_swapped" and self._active("tc_swapped", f.channel) is f:
                other = f.other if f.other is not None else (f.channel + 1) % len(self.wires)
                if channel in (f.channel, other):
                    return other if channel == f.channel else f.channel
        return channel

    def _wire_duties(self) -> list[float]:
        duties = self._wire_duties_applied()
        weak = self._active("weak_supply")
        if weak is not None:  # the heating power, not the PWM: the board still switches the duty it was sent
            duties = [d * weak.scale for d in duties]
        if self._identity_map:
            return duties
        wire_duty = [0.0] * len(self.wires)
        for channel, wire in enumerate(self.heater_map):
            wire_duty[wire] = duties[channel]
        return wire_duty

    def _apply_board_resets(self, t_s: float) -> float | None:
        """Rig time of a board reset due by t_s that has not been applied yet (None when there is none)."""
        for f in self.faults:
            if f.kind == "board_reset" and id(f) not in self._reset_handled and f.at_s <= t_s:
                self._reset_handled.add(id(f))
                return max(f.at_s, self._t)
        return None
