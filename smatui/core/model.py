"""The linear thermal model of one SMA wire, as in the paper.

Continuous form: dT/dt = alpha1*(T - T_amb) + alpha2*u, discretised by forward Euler with period dt:

    T[k+1] = a1*T[k] + a2*u[k] + a3,  a1 = 1 + alpha1*dt,  a2 = alpha2*dt,  a3 = -alpha1*T_amb*dt

The paper prints a2 = alpha2/dt; that is a typo (with its numbers only alpha2*dt = 5.844 makes sense).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import SmatuiError


class ModelError(SmatuiError, ValueError):
    """Coefficients that cannot describe a heatable, stable wire."""


@dataclass(frozen=True)
class ThermalModel:
    a1: float
    a2: float
    a3: float
    dt_s: float = 0.2

    def __post_init__(self) -> None:
        for name in ("a1", "a2", "a3", "dt_s"):
            if not math.isfinite(getattr(self, name)):
                raise ModelError(f"thermal model coefficient {name} is not a number; recalibrate the wire")
        if not self.dt_s > 0:
            raise ModelError(f"thermal model period dt_s={self.dt_s} must be positive")
        if not 0.0 < self.a1 < 1.0:
            raise ModelError(
                f"thermal model a1={self.a1:.5g} is outside (0, 1), so the model is unstable; recalibrate the wire"
            )
        if not self.a2 > 0.0:
            raise ModelError(
                f"thermal model a2={self.a2:.5g} <= 0 cannot heat the wire; check the heater wiring and recalibrate"
            )

    @classmethod
    def from_continuous(cls, t_amb_c: float, alpha1: float, alpha2: float, dt_s: float = 0.2) -> ThermalModel:
        return cls(a1=1.0 + alpha1 * dt_s, a2=alpha2 * dt_s, a3=-alpha1 * t_amb_c * dt_s, dt_s=dt_s)

    @classmethod
    def paper(cls) -> ThermalModel:
        """The coefficients the paper identified: T_amb 35.16 degC, alpha1 -0.079 /s, alpha2 29.22 degC/s, dt 0.2 s."""
        return cls.from_continuous(35.16, -0.079, 29.22, 0.2)

    @property
    def alpha1(self) -> float:
        return (self.a1 - 1.0) / self.dt_s

    @property
    def alpha2(self) -> float:
        return self.a2 / self.dt_s

    @property
    def t_amb_c(self) -> float:
        return self.a3 / (1.0 - self.a1)

    def predict(self, temp_c: float, duty: float) -> float:
        return self.a1 * temp_c + self.a2 * duty + self.a3

    def simulate(self, temp0_c: float, duties: np.ndarray) -> np.ndarray:
        """Free-run prediction: T[0] = temp0_c, then the model driven by ``duties`` (len(duties)+1 values)."""
        duties = np.asarray(duties, dtype=float)
        out = np.empty(len(duties) + 1)
        out[0] = temp0_c
        t = temp0_c
        a1, a2, a3 = self.a1, self.a2, self.a3
        for k, u in enumerate(duties):
            t = a1 * t + a2 * u + a3
            out[k + 1] = t
        return out

    def steady_state_c(self, duty: float) -> float:
        return (self.a2 * duty + self.a3) / (1.0 - self.a1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(t_amb_c=self.t_amb_c, alpha1=self.alpha1, alpha2=self.alpha2)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ThermalModel:
        """From JSON (``to_dict`` or ``smatui calibrate --json``); anything malformed raises ModelError."""
        if not isinstance(d, dict):
            raise ModelError(f"a thermal model is a JSON object with a1, a2, a3 and dt_s, not a {type(d).__name__}")
        values = {}
        for name in ("a1", "a2", "a3", "dt_s"):
            raw = d.get(name, 0.2) if name == "dt_s" else d.get(name)
            if raw is None:
                raise ModelError(
                    f"thermal model lacks '{name}' (or it is null): use a file written by 'smatui calibrate "
                    "--save-model'"
                )
            if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
                raise ModelError(f"thermal model '{name}' must be a number, not {raw!r}")
            try:
                values[name] = float(raw)
            except ValueError:
                raise ModelError(f"thermal model '{name}' must be a number, not {raw!r}") from None
        return cls(**values)
