"""The paper's force-window rule: which samples of a cycle its maximum force F_max^v is taken from.

* C2 (fixed time): from the first to the last sample of the ``heat`` phase the generator recorded.
* C1 (temperature setpoint): the second half of the first stretch with T > T_SET - 8 degC.

The control loop uses it for the live per-cycle summary and ``analysis.cycles`` for the report, so both
take F_max from the same samples.
"""

from __future__ import annotations

import numpy as np

from .phases import PHASE_HEAT

#: C1 window threshold below T_SET (degC), from the paper.
C1_BELOW_SET_C = 8.0


def window_c2(phase: np.ndarray, lo: int, hi: int) -> tuple[int, int] | None:
    """C2 window inside the cycle's samples [lo, hi): first to last ``heat`` sample."""
    heat = np.flatnonzero(phase[lo:hi] == PHASE_HEAT)
    if heat.size == 0:
        return None
    return lo + int(heat[0]), lo + int(heat[-1]) + 1


def window_c1(
    temp_c: np.ndarray, lo: int, hi: int, t_set_c: float, below_c: float = C1_BELOW_SET_C
) -> tuple[int, int] | None:
    """C1 window inside [lo, hi): second half of the first run with T above T_SET - below_c."""
    thr = t_set_c - below_c
    seg = temp_c[lo:hi]
    above = np.flatnonzero(seg > thr)  # NaN compares False: a lost reading never opens a window
    if above.size == 0:
        return None
    k = int(above[0])
    fell = np.flatnonzero(seg[k:] < thr)
    end = k + int(fell[0]) if fell.size else seg.size
    length = end - k
    return lo + k + length // 2, lo + end


def paper_window(controller: str, t_set_c: float | None, temps: list[float], phases: list[int]) -> tuple[int, int]:
    """Index range [start, end) of one cycle's force window, by the paper's rule.

    C2: the generator's heating period. C1: the second half of the stretch with T > T_SET - 8 degC.
    Empty range (0, 0) when the cycle never got there.
    """
    n = len(temps)
    if controller == "C1" and t_set_c is not None:
        win = window_c1(np.asarray(temps, dtype=float), 0, n, t_set_c)
    else:
        win = window_c2(np.asarray(phases, dtype=np.int8), 0, n)
    return win if win is not None else (0, 0)
