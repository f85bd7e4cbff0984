"""The simulated plant: one SMA wire per channel in a blocked limb, and the load cell.

Deliberately NOT the supervisor's linear model, so the supervisor meets model error as on the bench.
Every parameter lives in ``PlantParams``; the physics, per wire and per 0.2 s control period:

* Joule heating  q_heat * u * R_m / R(xi): at fixed supply voltage the power is V^2/R, and the wire's
  resistance falls by ``r_drop`` as it transforms to austenite (it shortens and thickens).
* Cooling        k_conv*(T - T_room)*(1 + k_nl*(T - T_room)): natural convection grows with the
  temperature difference, so a linear fit sees an ambient above the real room temperature.
* Latent heat    the martensite->austenite transformation absorbs ``latent_c`` degrees worth of heat
  (released again on the way back).
* Thermocouple   first-order lag ``tc_tau_s`` (epoxy bond), Gaussian noise, MCP9600's 1/16 degC steps.
* Blocked force  F = F_cap * health * xi, with xi the austenite fraction: rising on heating along a
  logistic in temperature centred at ``xi_t50_heat_c``, falling on cooling along one centred lower
  (``xi_t50_cool_c``): hysteresis. The limb's bending stress spreads and raises the transformation
  relative to the unloaded wire (As 88 / Af 98 degC), so the force keeps rising up to ~140 degC.
* Functional fatigue: health decays each cycle toward a floor h_inf(T_peak) at a rate set by the time
  spent hot, with a fast and a slow part (so decays look single- or double-exponential). Up to
  ``fatigue_knee_c`` the floor is ``h_floor``; above it the floor falls by ``h_slope_per_c`` per degree and
  scatters from cycle to cycle. Damage never heals: a lower floor later does not restore force.
* Load cell      Gaussian noise, rare outlier spikes, saturation at ``force_full_scale_n``.
* Bundle spread  each bundle (seed) draws its own F_cap, transformation temperatures and fatigue floor.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace
from math import exp

from mypy_extensions import mypyc_attr


@dataclass(frozen=True)
class PlantParams:
    dt_s: float = 0.2
    substeps: int = 2
    t_room_c: float = 24.0
    q_heat_c_per_s: float = 46.0  # heating rate at u = 1 in martensite, degC/s
    r_drop: float = 0.08  # fractional resistance drop martensite -> austenite
    k_conv_per_s: float = 0.052
    k_nl_per_c: float = 0.004
    latent_c: float = 8.0
    tc_tau_s: float = 0.35
    tc_noise_c: float = 0.08
    tc_step_c: float = 1.0 / 16.0
    xi_t50_heat_c: float = 97.0
    xi_width_heat_c: float = 8.5
    xi_t50_cool_c: float = 78.0
    xi_width_cool_c: float = 7.0
    f_cap_n: float = 2.25
    h_floor: float = 0.70
    fatigue_knee_c: float = 172.0
    h_slope_per_c: float = 0.0062
    h_scatter_per_c: float = 0.0012  # std of the per-cycle floor scatter per degree above the knee
    fatigue_rate_fast: float = 0.16
    fatigue_rate_slow: float = 0.030
    fatigue_fast_share: float = 0.35
    hot_ref_s: float = 25.0  # time above the transformation at which the rates apply as given
    force_noise_n: float = 0.012
    spike_prob: float = 0.0003
    spike_n: float = 1.2
    force_full_scale_n: float = 20.0
    # bundle-to-bundle spread (standard deviations)
    spread_f_cap: float = 0.02
    spread_t50_c: float = 2.5
    spread_h_floor: float = 0.012
    spread_hot_slope: float = 0.2


@dataclass(slots=True)  # read and written every period: slots make each access cheaper
class WireState:
    temp_c: float
    tc_c: float
    xi: float = 0.0
    peak_c: float = -math.inf
    xi_peak: float = 0.0
    hot_s: float = 0.0
    was_hot: bool = False


@dataclass
class Bundle:
    """The draw of one bundle's properties from the spread."""

    f_cap_n: float
    t50_shift_c: float
    h_floor: float
    hot_spread: float  # relative spread of the fatigue slope above the knee


def draw_bundle(params: PlantParams, rng: random.Random) -> Bundle:
    return Bundle(
        f_cap_n=params.f_cap_n * (1.0 + rng.gauss(0.0, params.spread_f_cap)),
        t50_shift_c=rng.gauss(0.0, params.spread_t50_c),
        h_floor=min(0.95, params.h_floor + rng.gauss(0.0, params.spread_h_floor)),
        hot_spread=rng.gauss(0.0, params.spread_hot_slope),
    )


_STEP_CACHE_MAX = 64


@dataclass(slots=True)
class StepConstants:
    """What the Euler substeps of one control step read: the step length's own values, then the (frozen) plant
    parameters of the inner loop, so that a step reads each as a field (native, compiled) instead of a look-up
    through the parameters."""

    n: int  # substeps
    h: float  # substep length, s
    tc_gain: float  # the thermocouple's lag over one substep
    t50_heat_c: float  # the bundle's transformation temperatures
    t50_cool_c: float
    q_heat: float
    r_drop: float
    k_conv: float
    k_nl: float
    latent: float
    w_heat: float
    w_cool: float
    t_room: float


def _logistic(x: float) -> float:
    if x < -40.0:
        return 0.0
    if x > 40.0:
        return 1.0
    return 1.0 / (1.0 + math.exp(-x))


# Compiled with the hot path (smatui/core/hot_path.py); tests subclass it.
@mypyc_attr(allow_interpreted_subclasses=True)
class WirePlant:
    """One wire: thermal state, transformation, fatigue."""

    def __init__(self, params: PlantParams, bundle: Bundle, rng: random.Random) -> None:
        self.p = params
        self.bundle = bundle
        self.rng = rng
        self.state = WireState(temp_c=params.t_room_c, tc_c=params.t_room_c)
        self._h = 1.0  # current health (fraction of fresh force)
        self._floor = 1.0  # the lowest long-life floor this wire has been driven toward
        self._loss_fast = 0.0
        self._loss_slow = 0.0
        self._cycle_factor = 1.0
        self.cycles_seen = 0
        self.at_rest = False  # True once undriven at room temperature: advancing it with no duty changes nothing
        # Per step length. The loop's steps differ from 0.2 s only in float rounding, a handful of distinct values
        # per run, so a small dict catches them all.
        self._steps: dict[float, StepConstants] = {}

    @property
    def health(self) -> float:
        return self._h

    def advance(self, duty: float, dt_s: float) -> None:
        # Hot path (every wire, every period): the Euler substeps with the state in locals. A substep that ends a
        # cycle runs the fatigue step (_end_cycle) right there, before the next substep.
        s = self.state
        temp, xi, tc = s.temp_c, s.xi, s.tc_c
        k = self._steps.get(dt_s)
        if k is None:
            k = self._make_steps(dt_s)
        t_room = k.t_room
        if duty == 0.0 and xi == 0.0 and abs(temp - t_room) < 1e-6 and abs(tc - temp) < 1e-6:
            self.at_rest = True  # an idle wire at room temperature stays there (keeps undriven channels cheap)
            return
        self.at_rest = False
        h, tc_gain, t50_h, t50_c = k.h, k.tc_gain, k.t50_heat_c, k.t50_cool_c
        r_drop, k_conv, k_nl, latent, w_heat, w_cool = k.r_drop, k.k_conv, k.k_nl, k.latent, k.w_heat, k.w_cool
        q = k.q_heat * duty
        peak, xi_peak, hot_s, was_hot = s.peak_c, s.xi_peak, s.hot_s, s.was_hot
        for _ in range(k.n):
            dtr = temp - t_room
            power = q / (1.0 - r_drop * xi)
            cooling = k_conv * dtr * (1.0 + k_nl * (dtr if dtr > 0.0 else 0.0))
            new_temp = temp + h * (power - cooling)
            # Transformation with hysteresis: xi only rises along the heating curve, falls along the cooling one.
            x = (new_temp - t50_h) / w_heat
            xi_heat = 0.0 if x < -40.0 else 1.0 if x > 40.0 else 1.0 / (1.0 + exp(-x))
            if xi_heat > xi:
                new_xi = xi_heat
            else:  # the cooling curve matters only when the heating one does not raise xi
                x = (new_temp - t50_c) / w_cool
                xi_cool = 0.0 if x < -40.0 else 1.0 if x > 40.0 else 1.0 / (1.0 + exp(-x))
                new_xi = xi_cool if xi_cool < xi else xi
            new_temp -= latent * (new_xi - xi)
            xi = new_xi
            temp = new_temp
            tc += (temp - tc) * tc_gain
            if temp > peak:
                peak = temp
            if xi > xi_peak:
                xi_peak = xi
            hot_s += xi * h  # time spent transformed, weighted by how much
            # A cycle ends when the wire has transformed noticeably and gone back to martensite.
            if xi > 0.15:
                was_hot = True
            elif was_hot and xi < 0.05:
                s.temp_c, s.xi, s.tc_c, s.peak_c, s.xi_peak, s.hot_s = temp, xi, tc, peak, xi_peak, hot_s
                self._end_cycle()
                peak, xi_peak, hot_s = s.peak_c, s.xi_peak, s.hot_s
                was_hot = False
        s.temp_c, s.xi, s.tc_c, s.peak_c, s.xi_peak, s.hot_s, s.was_hot = temp, xi, tc, peak, xi_peak, hot_s, was_hot

    def _make_steps(self, dt_s: float) -> StepConstants:
        p = self.p
        n = max(1, int(round(p.substeps * dt_s / p.dt_s)))
        h = dt_s / n
        k = StepConstants(
            n=n,
            h=h,
            tc_gain=1.0 - math.exp(-h / p.tc_tau_s),
            t50_heat_c=p.xi_t50_heat_c + self.bundle.t50_shift_c,
            t50_cool_c=p.xi_t50_cool_c + self.bundle.t50_shift_c,
            q_heat=p.q_heat_c_per_s,
            r_drop=p.r_drop,
            k_conv=p.k_conv_per_s,
            k_nl=p.k_nl_per_c,
            latent=p.latent_c,
            w_heat=p.xi_width_heat_c,
            w_cool=p.xi_width_cool_c,
            t_room=p.t_room_c,
        )
        if len(self._steps) >= _STEP_CACHE_MAX:  # odd gaps (a stalled loop, a drill) must not grow it
            self._steps.clear()
        self._steps[dt_s] = k
        return k

    def _end_cycle(self) -> None:
        """Functional fatigue from the cycle just finished (its peak temperature and time spent hot)."""
        p, s = self.p, self.state
        excess = max(0.0, s.peak_c - p.fatigue_knee_c)
        # The loss scales with how much of the wire transformed; above the knee it grows with temperature.
        floor = 1.0 - (1.0 - self.bundle.h_floor) * s.xi_peak
        floor -= p.h_slope_per_c * excess * (1.0 + self.bundle.hot_spread)
        floor = min(max(floor, 0.05), 1.0)
        if floor < self._floor:
            # Hotter than before: a new, lower floor opens more loss, split between the fast and slow parts.
            gap = self._h - floor
            self._loss_fast = p.fatigue_fast_share * gap
            self._loss_slow = (1.0 - p.fatigue_fast_share) * gap
            self._floor = floor
        drive = math.sqrt(max(s.hot_s, 0.0) / p.hot_ref_s)
        self._loss_fast *= math.exp(-p.fatigue_rate_fast * drive)
        self._loss_slow *= math.exp(-p.fatigue_rate_slow * drive)
        # Damage never heals: a cooler cycle (higher floor) cannot give force back.
        self._h = min(self._h, self._floor + self._loss_fast + self._loss_slow)
        # Above the knee the force also scatters from cycle to cycle.
        self._cycle_factor = 1.0 + self.rng.gauss(0.0, p.h_scatter_per_c * excess) if excess > 0 else 1.0
        self.cycles_seen += 1
        s.peak_c = -math.inf
        s.xi_peak = 0.0
        s.hot_s = 0.0

    def force_n(self) -> float:
        return self.bundle.f_cap_n * self._h * self._cycle_factor * self.state.xi

    def export_state(self) -> dict:
        """The wire's fatigue state, so a bundle keeps its history from one session to the next."""
        return {
            "health": self._h,
            "floor": self._floor,
            "loss_fast": self._loss_fast,
            "loss_slow": self._loss_slow,
            "cycles_seen": self.cycles_seen,
        }

    def restore_state(self, state: dict) -> None:
        self._h = float(state["health"])
        self._floor = float(state["floor"])
        self._loss_fast = float(state["loss_fast"])
        self._loss_slow = float(state["loss_slow"])
        self.cycles_seen = int(state["cycles_seen"])


@dataclass(frozen=True)
class LiftParams:
    """The validation lift: the limb on its side, a 50 g mass at the tip, moving freely.

    The wire's available force (what the blocked test measures) bends the limb against its own
    stiffness and the mass: tip travel along an arc of the limb's length, proportional to the force
    beyond what the mass and friction take, reached through a first-order lag.
    """

    mass_kg: float = 0.050
    dead_force_n: float = 0.10  # friction and the mass's share that the wire must overcome first
    stiffness_n_per_mm: float = 0.05
    limb_length_mm: float = 120.0
    tau_s: float = 0.4


class LiftLoad:
    """Tip position of the free limb, driven by the wires' available force."""

    def __init__(self, params: LiftParams) -> None:
        self.p = params
        self.travel_mm = 0.0

    def advance(self, force_n: float, dt_s: float) -> None:
        p = self.p
        target = max(0.0, force_n - p.dead_force_n) / p.stiffness_n_per_mm
        self.travel_mm += (target - self.travel_mm) * (1.0 - math.exp(-dt_s / p.tau_s))

    def tip_mm(self) -> tuple[float, float]:
        """(dx, dy) of the tip from its rest position, in the plane the camera sees."""
        theta = self.travel_mm / self.p.limb_length_mm
        length = self.p.limb_length_mm
        return length * math.sin(theta), length * (1.0 - math.cos(theta))


def with_overrides(params: PlantParams, **overrides) -> PlantParams:
    return replace(params, **overrides)


# --- the plant's own long-life curve --------------------------------------------------------------------
def long_life_force_n(params: PlantParams, peak_c: float, bundle: Bundle | None = None) -> float:
    """Blocked force after infinitely many identical cycles that each peak at ``peak_c``, without noise.

    From ``WirePlant._end_cycle``: every cycle drives the health toward the floor
    1 - (1 - h_floor) * xi_peak - h_slope * max(0, peak - knee) (clipped to [0.05, 1]); both loss parts decay
    away, so the health ends on the floor, and the cycle's highest force is F_cap * floor * xi_peak, with
    xi_peak the heating curve's austenite fraction at the peak. The time spent hot only sets how fast the
    floor is reached, which is why the two generators share one long-life curve. ``bundle`` defaults to the
    spread's centre (no draw).
    """
    b = bundle or Bundle(params.f_cap_n, 0.0, params.h_floor, 0.0)
    xi = _logistic((peak_c - (params.xi_t50_heat_c + b.t50_shift_c)) / params.xi_width_heat_c)
    floor = (
        1.0
        - (1.0 - b.h_floor) * xi
        - params.h_slope_per_c * max(0.0, peak_c - params.fatigue_knee_c) * (1.0 + b.hot_spread)
    )
    return b.f_cap_n * min(max(floor, 0.05), 1.0) * xi


def long_life_curve_n(params: PlantParams, t_set_c) -> list[float]:
    """The plant's noise-free F_inf at each T_SET, for either generator.

    The supervisor holds each cycle's peak wire temperature at T_SET: in the noise-free simulation the
    peaks were within 0.3 degC of T_SET up to 160 degC and 1-5 degC below it at 175-240 degC (the nominal
    model's margin), so the curve uses the peak = T_SET; above the knee it is then slightly pessimistic.
    """
    return [long_life_force_n(params, float(t)) for t in t_set_c]
