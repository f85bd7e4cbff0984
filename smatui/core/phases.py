"""Phase codes of a cycle trajectory, shared by the control loop's record and the analysis.

A trajectory labels every sample with the generator's phase. Sessions may store them as small
integers (``Phase``) or as strings ('idle', 'heat', 'hold', 'cool'); ``as_phase_codes``
accepts either so the analysis does not care which. The generators label their steps with ``Phase`` too.
"""

from __future__ import annotations

import enum

import numpy as np


class Phase(enum.IntEnum):
    IDLE = 0  # before the first cycle, or after the run
    HEAT = 1  # generator asks for heat (C1: until T_SET - 8 degC; C2: the 45 s heating period)
    HOLD = 2  # C1 only: temperature held at T_SET for 20 s
    COOL = 3  # heater off, cooling


# The analysis' names for the codes (importers and tests use them).
PHASE_IDLE, PHASE_HEAT, PHASE_HOLD, PHASE_COOL = Phase.IDLE, Phase.HEAT, Phase.HOLD, Phase.COOL

PHASE_NAMES = {int(p): p.name.lower() for p in Phase}
_CODES = {name: code for code, name in PHASE_NAMES.items()}


def as_phase_codes(phase) -> np.ndarray:
    """Return ``phase`` as an int8 array of PHASE_* codes.

    Accepts an array/sequence of ints, of str, or of bytes (as h5py returns fixed-length strings).
    Raises ValueError naming the first unknown label.
    """
    arr = np.asarray(phase)
    if arr.dtype.kind in "iu":
        bad = ~np.isin(arr, list(PHASE_NAMES))
        if bad.any():
            raise ValueError(f"unknown phase code {arr[bad][0]!r} at sample {int(np.flatnonzero(bad)[0])}")
        return arr.astype(np.int8)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError("phase codes given as floats must be whole numbers")
        return as_phase_codes(arr.astype(np.int64))
    out = np.empty(arr.shape, dtype=np.int8)
    for i, label in enumerate(arr.ravel()):
        if isinstance(label, bytes):
            label = label.decode("ascii", "replace")
        code = _CODES.get(str(label).strip().lower())
        if code is None:
            raise ValueError(f"unknown phase label {label!r} at sample {i}")
        out.ravel()[i] = code
    return out
