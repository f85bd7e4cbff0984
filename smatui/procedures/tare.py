"""Tare the load cell: set its zero on the rig from fresh readings with the limb unloaded.

The hot-swap checklist's load-cell step asks for a zero within 0.1 N; after a bundle swap the foot's preload
or the cell's drift moves it. ``tare_load_cell`` (``smatui tare`` and the checklist's t key call it):

1. every heater off (and off on every way out);
2. ``CHECK_READS`` readings: refused when no wire's thermocouple reads (no way to know the wires are cold),
   when a wire reads above ``WARM_WIRE_C`` (a warm wire may still hold austenite and pull on the limb: that
   force would become the zero), when the load cell gives no reading or sits at its rail, or when the
   force wanders (robust SD above ``STEADY_SD_N``, the checklist's own steadiness limit: a hand on the limb,
   a swinging foot);
3. the rig's own tare (``rig.capabilities.Tares``): the board averages 32 fresh HX711 conversions and stores
   the tare in its EEPROM (SET_CONFIG tare), so every later run and the checklist use it; the simulated rig
   keeps its offset for the life of the rig object;
4. ``CHECK_READS`` readings again (after ``SETTLE_READS``, frames the board sent before the tare took effect):
   the residual (what the cell reads now, about 0 N) and the noise.

A static load (a weight left on the limb) cannot be told from a drifted zero; a zero that moved by more than
``SHIFT_WARN_N`` is taken, and the result says so (``warning``): check that the limb is unloaded.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from ..core.errors import SmatuiError
from ..rig.base import Rig, RigError, RigStatus, Sample
from ..rig.capabilities import Tares
from .checks import CheckParams

TARE_SAMPLES = 32  # conversions the rig averages (SerialRig.tare's default)
CHECK_READS = 10  # readings before (unloaded? steady?) and after (residual, noise): 1 s on the board
SETTLE_READS = 3  # readings skipped after the tare: frames sent before it took effect
WARM_WIRE_C = 45.0  # a wire warmer than this may still pull on the limb
STEADY_SD_N = CheckParams().lc_steady_n  # the checklist's steadiness limit (0.08 N)
SHIFT_WARN_N = 0.5  # a zero that moves more than this: a load left on the limb? (said, not refused)
_FORCE_BAD = int(RigStatus.FORCE_MISSING | RigStatus.FORCE_STUCK)
_SATURATED = int(RigStatus.FORCE_SATURATED)


class TareError(SmatuiError):
    """The load cell cannot be tared now; the message says why and what to do (nothing was changed)."""


@dataclass(frozen=True)
class TareResult:
    backend: str
    offset: float  # the tare the rig stored, in ``offset_unit``
    offset_unit: str  # "counts" (the board's HX711) or "N" (the simulated cell)
    zero_shift_n: float  # what the cell read before, relative to the old zero: how far the zero moved
    residual_n: float  # what it reads after the tare (about 0)
    noise_sd_n: float  # SD of the readings after the tare
    samples: int  # conversions averaged by the rig
    stored: str  # where the tare is kept
    warning: str | None = None

    def to_json(self) -> dict:
        return {
            "rig": self.backend,
            "offset": self.offset,
            "offset_unit": self.offset_unit,
            "zero_shift_n": round(self.zero_shift_n, 4),
            "residual_n": round(self.residual_n, 4),
            "noise_sd_n": round(self.noise_sd_n, 5),
            "samples": self.samples,
            "stored": self.stored,
            "warning": self.warning,
        }

    def line(self) -> str:
        """One line for the command and the checklist."""
        offset = f"{self.offset:d} counts" if self.offset_unit == "counts" else f"{self.offset:+.4f} N"
        text = (
            f"load cell tared: zero {offset} (moved {self.zero_shift_n:+.3f} N), now reads {self.residual_n:+.3f} N, "
            f"noise SD {self.noise_sd_n:.4f} N; kept in {self.stored}"
        )
        return text + (f" (warning: {self.warning})" if self.warning else "")


def _robust(forces: list[float]) -> tuple[float, float]:
    """(mean, SD) with isolated glitches set aside, as the checklist's load-cell check counts them."""
    centre = statistics.median(forces)
    mad_sd = 1.4826 * statistics.median(abs(f - centre) for f in forces)
    inliers = [f for f in forces if abs(f - centre) <= max(CheckParams().lc_spike_n, 6.0 * mad_sd)]
    return statistics.fmean(inliers), statistics.pstdev(inliers)


def _forces(samples: list[Sample], when: str) -> list[float]:
    if any(s.status & _SATURATED for s in samples):
        raise TareError(
            f"the load cell is at its rail {when}: something presses hard on the plate; unload the limb (the foot "
            "just touching), then tare again"
        )
    forces = [s.force_n for s in samples if math.isfinite(s.force_n) and not s.status & _FORCE_BAD]
    if len(forces) < len(samples):
        raise TareError(
            f"the load cell gave no reading in {len(samples) - len(forces)} of {len(samples)} samples {when}: "
            "check the HX711 cable and its power, then tare again"
        )
    return forces


def _check_unloaded(samples: list[Sample]) -> tuple[float, float]:
    """Refuse (TareError) unless the wires are cold and the force steady; (mean force, SD) before the tare."""
    # A board just connected flags its first frames stale until every amplifier has converted: readings count
    # where they are usable.
    usable = [s.temps_c[ch] for s in samples for ch in range(len(s.temps_c)) if not s.sensor_fault(ch)]
    if not usable:
        raise TareError(
            "no thermocouple reads, so the wires may be warm and pulling on the limb: connect the thermocouples "
            "(the checklist's thermocouple step), then tare again"
        )
    warmest = max(usable)
    if warmest > WARM_WIRE_C:
        raise TareError(
            f"a wire reads {warmest:.1f} degC: a warm wire may still pull on the limb; let every wire cool below "
            f"{WARM_WIRE_C:g} degC, then tare again"
        )
    zero, sd = _robust(_forces(samples, "before the tare"))
    if sd > STEADY_SD_N:
        raise TareError(
            f"the force wanders (SD {sd:.3f} N over {len(samples)} readings, limit {STEADY_SD_N:g} N): make sure "
            "nothing touches the limb or the plate, then tare again"
        )
    return zero, sd


def tare_load_cell(rig: Rig, n_samples: int = TARE_SAMPLES) -> TareResult:
    """Set the load cell's zero on ``rig`` with the limb unloaded (see the module's text). Heaters stay off.

    Raises TareError (what to do) when the rig has no tare, the load cell gives no reading, a wire is warm or
    the force is not steady; RigError/LinkLost from the rig itself.
    """
    backend = rig.info.backend
    if not isinstance(rig, Tares):
        raise TareError(f"the {backend} rig cannot set a load-cell zero: tare on the sim, emulated or serial rig")
    try:
        rig.all_off()
        before = [rig.read_sample() for _ in range(CHECK_READS)]
        zero_before, _ = _check_unloaded(before)
        try:
            offset = rig.tare(n_samples)
        except RigError as exc:
            raise TareError(str(exc)) from None
        # The board's frames already on their way when the tare was acknowledged still carry the old zero.
        after = [rig.read_sample() for _ in range(SETTLE_READS + CHECK_READS)][SETTLE_READS:]
        residual, noise = _robust(_forces(after, "after the tare"))
    finally:
        rig.all_off()
    counts = isinstance(offset, int)
    warning = None
    if abs(zero_before) > SHIFT_WARN_N:
        warning = f"the zero moved by {zero_before:+.3f} N: if a load was left on the limb, unload it and tare again"
    stored = "the board's EEPROM (every later run uses it)" if counts else "this simulated rig until it is closed"
    return TareResult(
        backend=backend,
        offset=int(offset) if counts else round(float(offset), 5),
        offset_unit="counts" if counts else "N",
        zero_shift_n=zero_before,
        residual_n=residual,
        noise_sd_n=noise,
        samples=n_samples,
        stored=stored,
        warning=warning,
    )
