"""Heat put into a wire must raise its reading: the heating watch without a model, and the diagnosis that names
why a reading does not follow the heat.

The model-based net (control/plausibility.py) needs a calibrated model, so a calibration run, and any run before a
model exists, had none: a thermocouple off the wire let a calibration heat a wire nobody measured. This watch needs
only what every wire of the lab shares. It runs a *lower bound* of any of the lab's wires from the duties applied,

    R[k+1] = R[k] * exp(-dt / TAU_MIN_S) + ALPHA2_MIN_C_PER_S * TAU_MIN_S * (1 - exp(-dt / TAU_MIN_S)) * u[k - d]

(the slowest heating, the fastest cooling, the longest input dead time d), and asks the reading to have risen
above the lowest reading of the run by at least ``RISE_SHARE`` of that bound once the bound says
``ARM_RISE_C``. A wire at a hot steady state under constant duty is no false alarm: the bound is at its own
steady state too, below the wire's; a thermocouple that comes off a hot wire reads the room again while the bound
stays high, and is caught within ``CONSECUTIVE`` periods.

The bounds
----------
- ``ALPHA2_MIN_C_PER_S`` 29 degC/s at full duty: the lab's wires heat at 29-62 degC/s (the simulated plant at 46,
  its fitted model 41; the emulator's plant is the paper's 29.2, fitted 28.6 through its 18-bit conversions).
- ``TAU_MIN_S`` 12.5 s: the lab's cooling time constants are 13-31 s, the paper's wire (the emulator's plant)
  12.7 s, the simulated plant 19 s near the room and 14 s at 110 degC where convection is stronger; the bound
  cools at least as fast as any of them.
- ``DEAD_TIME_S`` 2.5 s: the longest input dead time measured on the lab's wires (the simulated thermocouple lags
  0.35 s); heat counts only after it.
- ``RISE_SHARE`` 0.5: the reading must rise by half the bound; the other half covers what the linear bound does
  not (latent heat, 8 degC worth on the simulated wire, and convection growing with temperature).
- ``ARM_RISE_C`` 15 degC: the bound must promise a rise far above the readings' noise (a few tenths of a degC,
  a detached junction 0.25 degC sd) before it is judged; 7.5 degC of rise is then asked.
- ``CONSECUTIVE`` 3 periods (0.6 s at 0.2 s): one stale or noisy reading does not end a run.

With the calibration's duties (uniform in 0-0.6) the bound reaches 15 degC within about 4 s of heat (2.5 s of it
the dead time), while a wire of 46 degC/s gains about 14 degC/s at the mean duty: a detached thermocouple at the
start of a calibration is caught with the wire near 100 degC on the simulated rig, below the calibration's ceiling
plus 25 degC (tests/control/test_heat_rise.py measures it).

The diagnosis
-------------
Whichever net finds the reading behind the heat, ``name_cause`` tells the causes apart where the signature allows:
``tc_reversed`` (the reading fell below where it started while its wire heated: the MCP9600 reads
2 * cold junction - wire with the leads reversed), ``tc_swapped`` (another channel, not driven, rose instead:
the thermocouples sit on each other's wire), ``weak_heating`` (the reading rises, but by less than the heat must
give: a weak supply or a bad heater connection), else ``tc_detached``.
"""

from __future__ import annotations

import math
from typing import Final

from ..core.faults import FaultRecord

TC_DETACHED: Final = "tc_detached"
WEAK_HEATING: Final = "weak_heating"
TC_SWAPPED: Final = "tc_swapped"
TC_REVERSED: Final = "tc_reversed"
CAUSES: Final = (TC_DETACHED, WEAK_HEATING, TC_SWAPPED, TC_REVERSED)

ALPHA2_MIN_C_PER_S: Final = 29.0
TAU_MIN_S: Final = 12.5
DEAD_TIME_S: Final = 2.5
RISE_SHARE: Final = 0.5
ARM_RISE_C: Final = 15.0
CONSECUTIVE: Final = 3
#: The reading responded: it rose by at least this share of what the heat must give (and 3 degC), and is not
#: falling. Below it the reading ignores the heat.
WEAK_SHARE: Final = 0.2
WEAK_MIN_RISE_C: Final = 3.0
#: The model-based net's: the reading's response over the window (the reading minus the model's run without heat)
#: is at least this share of the heater's part. A detached thermocouple's is about 0 from the room and far below
#: 0 off a hot wire; 20 % of the supply's power mid-hold on the simulated rig still shows about 0.2.
RESPONSE_WEAK_SHARE: Final = 0.1
#: Below its start by this much while heating: a reversed thermocouple (a detached one never reads below the room).
REVERSED_DROP_C: Final = 5.0
#: Another channel risen by this much above its start while only this one heats: the thermocouples are swapped.
SWAPPED_RISE_C: Final = 10.0


#: A cycle whose readings show less than this share of the model's heating (CycleModelError.heating_gain) warns
#: weak heating. The simulated rig with its nominal model shows 0.93-1.05 at T_SET 100-240 degC (C1 and C2); 80 % of
#: the supply's power gives about 0.8 (tests/control/test_weak_heating.py).
WEAK_GAIN: Final = 0.85


def weak_heating_text(channel: int, cycle: int, gain: float) -> str:
    """The ``weak_heating`` warning: the readings show ``gain`` of the model's heating (``channel`` -1: not named,
    ``cycle`` 0: not said)."""
    who = f"channel {channel}" if channel >= 0 else "the wire"
    when = f"cycle {cycle}: " if cycle > 0 else ""
    return (
        f"{when}{who} heats at {100 * gain:.0f} % of what the model says: the heater is weak; check the "
        "heater supply (its voltage and current limit) and the heater's connection, or recalibrate"
    )


def name_cause(channel: int, temps: tuple[float, ...], first: tuple[float, ...], responded: bool) -> str:
    """The cause of a reading that does not follow its wire's heat (one of ``CAUSES``), from this period's readings
    ``temps``, the run's first ones ``first``, and whether the reading still responded to the heat."""
    own = temps[channel]
    if own < first[channel] - REVERSED_DROP_C:
        return TC_REVERSED
    own_rise = own - first[channel]
    for j in range(len(temps)):
        if j != channel and temps[j] - first[j] >= SWAPPED_RISE_C and temps[j] - first[j] > own_rise:
            return TC_SWAPPED
    return WEAK_HEATING if responded else TC_DETACHED


def cause_record(cause: str, channel: int, temps: tuple[float, ...], first: tuple[float, ...], why: str) -> FaultRecord:
    """The fault for ``cause``: what the readings say (``why``: the numbers the net judged) and what to do."""
    temp = temps[channel]
    if cause == TC_REVERSED:
        return FaultRecord(
            TC_REVERSED,
            f"channel {channel} fell to {temp:.1f} degC from {first[channel]:.1f} degC while its wire heated ({why}): "
            "its thermocouple is reversed",
            "swap the thermocouple's two leads at the amplifier, then restart the run",
            sep="; ",
        )
    if cause == TC_SWAPPED:
        j = max((k for k in range(len(temps)) if k != channel), key=lambda k: temps[k] - first[k])
        return FaultRecord(
            TC_SWAPPED,
            f"channel {j} rose {temps[j] - first[j]:.0f} degC while channel {channel} heated and read "
            f"{temp:.1f} degC ({why}): the thermocouples of channels {channel} and {j} are swapped between the wires",
            "put each thermocouple on its own wire (or swap their connectors), then restart the run",
            sep="; ",
        )
    if cause == WEAK_HEATING:
        return FaultRecord(
            WEAK_HEATING,
            f"channel {channel} reads {temp:.1f} degC and rises, but too slowly for the heat put in ({why}): "
            "the heater is weak",
            "check the heater supply (its voltage and current limit) and the heater's connection, then restart the run",
            sep="; ",
        )
    return FaultRecord(
        TC_DETACHED,
        f"channel {channel} reads {temp:.1f} degC, which does not follow the heat put in ({why}): the thermocouple "
        "has probably come off the wire",
        "check its bond, then restart the run",
        sep="; ",
    )


class HeatRiseWatch:
    """The model-free watch of one channel: ``update`` every period with the reading and the duty applied in the
    period before it; True once the reading has stayed below ``RISE_SHARE`` of the bound for ``CONSECUTIVE``
    periods (``bound_c``, ``rise_c`` and ``responded`` then say what was judged)."""

    def __init__(self, period_s: float) -> None:
        decay = math.exp(-period_s / TAU_MIN_S)
        self._decay = decay
        self._gain = ALPHA2_MIN_C_PER_S * TAU_MIN_S * (1.0 - decay)
        self._delay = [0.0] * max(1, round(DEAD_TIME_S / period_s))  # the duties on their way, oldest at _pos
        self._pos = 0
        self._recent = [math.nan] * max(1, round(1.0 / period_s))  # the last second's readings
        self._rpos = 0
        self.bound_c = 0.0
        self.low_c = math.inf  # the lowest reading of the run
        self.rise_c = 0.0
        self.responded = False
        self._over = 0

    def update(self, temp_c: float, last_u: float) -> bool:
        delay = self._delay
        pos = self._pos
        arriving = delay[pos]
        delay[pos] = last_u
        self._pos = pos + 1 if pos + 1 < len(delay) else 0
        bound = self.bound_c = self.bound_c * self._decay + self._gain * arriving
        if not -math.inf < temp_c < math.inf:
            self._over = 0
            return False
        recent = self._recent
        second_ago = recent[self._rpos]
        recent[self._rpos] = temp_c
        self._rpos = self._rpos + 1 if self._rpos + 1 < len(recent) else 0
        if temp_c < self.low_c:
            self.low_c = temp_c
        rise = self.rise_c = temp_c - self.low_c
        if bound < ARM_RISE_C or rise >= RISE_SHARE * bound:
            self._over = 0
            return False
        self._over += 1
        falling = temp_c < second_ago - 0.5  # NaN a second ago: not falling
        self.responded = rise >= WEAK_SHARE * bound and rise >= WEAK_MIN_RISE_C and not falling
        return self._over >= CONSECUTIVE
