"""Per-cycle maximum force F_max^v, with the paper's windows and a deterministic outlier rule.

Windows (paper, "Experimental Procedures"):

* **C2 (fixed time)**: the samples of cycle v whose trajectory phase is ``heat``, i.e. from the start of
  heating to the end of the 45 s heating period, as the controller itself recorded it.
* **C1 (temperature setpoint)**: from the first sample k of cycle v with T > T_SET - 8 degC up to (not
  including) the next sample with T < T_SET - 8 degC (or the end of the cycle if T never falls back);
  the first half is dropped as transient: the window is [k + K//2, k + K) with K its length.

Outliers (the paper removed them by hand; here by rule, so a reviewer can see and repeat it):
inside each window, finite force samples are compared with a centred rolling median of ``window``
samples (at the ends the series is continued by a robust Theil-Sen line, so a slope is not mistaken
for a spike). A sample whose residual exceeds ``k`` robust standard deviations (1.4826 * MAD of the
window's residuals, floored at ``min_scale_n``) is removed, worst first, and the median recomputed
without it (see ``outlier_mask``). Two or more consecutive samples beyond the threshold on the same side
are a short peak, not a spike, and are kept, unless they lie more than ``glitch_rel`` (50 %) of the
window's median force away from the rolling median: a real force does not double and fall back within
0.4 s, while an HX711 glitch or a dropped reading does. Windows shorter than ``window`` samples are not
filtered. The
removed sample indices are returned with every cycle. NaN force samples are missing, not removed.
F_max^v is then the maximum of what is left.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.ndimage import median_filter

from smatui.core.phases import as_phase_codes
from smatui.core.windows import C1_BELOW_SET_C, window_c1, window_c2


@dataclass(frozen=True)
class OutlierRule:
    """Rolling-median / MAD spike filter applied inside each window (see module docstring)."""

    window: int = 7  # samples in the rolling median; 7 samples = 1.4 s at 5 Hz, removes spikes up to 3 samples long
    k: float = 5.0  # threshold in robust standard deviations
    min_scale_n: float = 0.01  # floor on the robust SD: a flat or quantised force must not flag every wiggle
    max_passes: int = 10  # detect-remove-recompute passes (see outlier_mask)
    glitch_rel: float = 0.5  # a run of >= 2 samples is removed only beyond this fraction of the median force
    enabled: bool = True


@dataclass(frozen=True)
class CycleMax:
    """Maximum force of one cycle. ``f_max_n`` is NaN unless ``status == 'ok'``.

    ``start``/``stop`` index the input arrays (stop is one past the last sample of the window);
    ``removed`` holds the indices the outlier rule removed.
    """

    cycle: int
    f_max_n: float
    t_at_max_s: float
    start: int
    stop: int
    removed: tuple[int, ...]
    status: str  # 'ok', 'no_window' (no samples qualify), 'no_force' (window has no finite force)
    message: str = ""


def _median(x: np.ndarray) -> float:
    """Median of a small 1-D array (np.median's overhead dominates at these sizes)."""
    s = np.sort(x)
    return 0.5 * float(s[(s.size - 1) // 2] + s[s.size // 2])


@lru_cache(maxsize=8)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _theil_sen(y: np.ndarray) -> tuple[float, float]:
    """Robust line (intercept at index 0, slope per sample): median of pairwise slopes."""
    i, j = _pairs(y.size)
    slope = _median((y[j] - y[i]) / (j - i))
    return _median(y - slope * np.arange(y.size)), slope


def rolling_median(f: np.ndarray, size: int) -> np.ndarray:
    """Centred rolling median; the ends are padded by a robust line through the first/last ``size`` samples.

    Mirrored or repeated padding would bias the median on a slope: on a rising force the true maximum
    at the end of a window would look like an outlier. A Theil-Sen line continues the trend and
    ignores a spike at the very end.
    """
    h = size // 2
    head_b, head_m = _theil_sen(f[:size])
    tail_b, tail_m = _theil_sen(f[-size:])
    left = head_b + head_m * np.arange(-h, 0)
    right = tail_b + tail_m * (size - 1 + np.arange(1, h + 1))
    padded = np.concatenate((left, f, right))
    return median_filter(padded, size=size, mode="nearest")[h : h + f.size]


def outlier_mask(force_n: np.ndarray, rule: OutlierRule = OutlierRule()) -> np.ndarray:
    """Boolean mask of the outliers in ``force_n`` (all finite) by ``rule``.

    Passes repeat until nothing is flagged (at most ``rule.max_passes``): each pass flags samples beyond
    k robust SDs of the rolling median and removes those at least half as far out as the worst one.
    A big spike also shifts the median of its neighbours; removing it first and recomputing keeps those
    neighbours, while a smaller second spike is still caught in a later pass.
    """
    f = np.asarray(force_n, dtype=float)
    size = rule.window | 1  # odd
    out = np.zeros(f.size, dtype=bool)
    if not rule.enabled:
        return out
    peak = np.zeros(f.size, dtype=bool)  # samples kept as part of a genuine short peak
    for _ in range(rule.max_passes):
        keep = np.flatnonzero(~out)
        if keep.size < size:
            break  # too few samples to tell a spike from the signal
        resid = f[keep] - rolling_median(f[keep], size)
        scale = max(1.4826 * _median(np.abs(resid - _median(resid))), rule.min_scale_n)
        dev = np.abs(resid)
        flagged = dev > rule.k * scale
        peak[keep[_short_peaks(flagged, resid, rule.glitch_rel * abs(_median(f[keep])))]] = True
        flagged &= ~peak[keep]
        if not flagged.any():
            break
        out[keep[flagged & (dev >= 0.5 * dev[flagged].max())]] = True
    return out


def _short_peaks(flagged: np.ndarray, resid: np.ndarray, glitch_n: float) -> np.ndarray:
    """Flagged runs of >= 2 consecutive samples on one side whose deviation stays within ``glitch_n``."""
    side = np.where(flagged, np.sign(resid), 0.0)
    keep = np.zeros(flagged.size, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([0.0], side, [0.0]))) != 0)
    for lo, hi in zip(edges[:-1], edges[1:]):
        if side[lo] != 0 and hi - lo >= 2 and np.max(np.abs(resid[lo:hi])) <= glitch_n:
            keep[lo:hi] = True
    return keep


def _cycle_bounds(cycle: np.ndarray) -> dict[int, tuple[int, int]]:
    """{cycle number: (first, one past last) sample index} for cycles >= 1; cycles must not decrease."""
    if cycle.size and np.any(np.diff(cycle) < 0):
        i = int(np.flatnonzero(np.diff(cycle) < 0)[0]) + 1
        raise ValueError(f"cycle numbers decrease at sample {i}: the trajectory is not in time order")
    change = np.flatnonzero(np.diff(cycle)) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [cycle.size]))
    return {int(cycle[s]): (int(s), int(e)) for s, e in zip(starts, stops) if cycle[s] >= 1}


def cycle_maxima(
    t_s,
    temp_c,
    force_n,
    cycle,
    phase,
    *,
    controller: str,
    t_set_c: float | None = None,
    outliers: OutlierRule = OutlierRule(),
    below_c: float = C1_BELOW_SET_C,
) -> list[CycleMax]:
    """F_max^v for every cycle v >= 1 of one trial.

    ``controller`` is 'C1' or 'C2' (case-insensitive); C1 needs ``t_set_c``. ``cycle`` is the
    controller's cycle number per sample (0 before the first cycle), ``phase`` its phase per sample
    (PHASE_* codes or labels). Arrays must have equal length and be in time order.
    """
    t = np.asarray(t_s, dtype=float)
    temp = np.asarray(temp_c, dtype=float)
    force = np.asarray(force_n, dtype=float)
    cyc = np.asarray(cycle)
    if cyc.dtype.kind == "f":
        cyc = np.nan_to_num(cyc, nan=0.0)
    cyc = cyc.astype(np.int64)
    ph = as_phase_codes(phase)
    n = t.size
    if not (temp.size == force.size == cyc.size == ph.size == n):
        raise ValueError("t_s, temp_c, force_n, cycle and phase must have the same length")
    gen = controller.strip().upper()
    if gen not in ("C1", "C2"):
        raise ValueError(f"controller must be 'C1' or 'C2', not {controller!r}")
    if gen == "C1" and t_set_c is None:
        raise ValueError("C1 windows need t_set_c")

    results = []
    for v, (lo, hi) in _cycle_bounds(cyc).items():
        win = window_c2(ph, lo, hi) if gen == "C2" else window_c1(temp, lo, hi, float(t_set_c), below_c)
        if win is None:
            why = (
                "no heating phase in the trajectory"
                if gen == "C2"
                else f"temperature never above T_SET - {below_c:g} degC"
            )
            results.append(CycleMax(v, np.nan, np.nan, lo, lo, (), "no_window", why))
            continue
        start, stop = win
        idx = np.arange(start, stop)
        finite = np.isfinite(force[idx])
        idx = idx[finite]
        if idx.size == 0:
            results.append(CycleMax(v, np.nan, np.nan, start, stop, (), "no_force", "no force reading in the window"))
            continue
        bad = outlier_mask(force[idx], outliers)
        keep = idx[~bad]
        best = int(keep[np.argmax(force[keep])])
        results.append(
            CycleMax(v, float(force[best]), float(t[best]), start, stop, tuple(int(i) for i in idx[bad]), "ok")
        )
    return results


def maxima_arrays(results: list[CycleMax]) -> tuple[np.ndarray, np.ndarray]:
    """(cycles, f_max_n) of the cycles with a valid maximum, ready for ``fits.fit_decay``."""
    ok = [r for r in results if r.status == "ok"]
    return (np.array([r.cycle for r in ok], dtype=np.int64), np.array([r.f_max_n for r in ok], dtype=float))


def removed_by_cycle(results: list[CycleMax]) -> dict[int, tuple[int, ...]]:
    """{cycle: removed sample indices} for cycles where the outlier rule removed something."""
    return {r.cycle: r.removed for r in results if r.removed}
