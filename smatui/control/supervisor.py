"""The paper's one-step predictive temperature supervisor.

The largest duty whose predicted next temperature stays at the setpoint is u* = (T_SET - a1*T - a3)/a2.
A discount gamma in (0, 1] absorbs model error, but shifts the closed-loop equilibrium, so the setpoint is
moved to T_SET' = (1/gamma - a1*(1-gamma)/gamma)*T_SET - a3*(1-gamma)/gamma, which makes the loop
u = gamma*u*(T_SET') settle exactly at T_SET on the model. The applied duty is min(u_hat, gamma*u*),
clipped to [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.model import ThermalModel


@dataclass(frozen=True, slots=True)
class SupervisedDuty:
    duty: float  # applied duty, 0..1
    limited: bool  # True when the supervisor lowered the nominal duty
    u_max: float  # gamma*u*, the largest duty the supervisor allowed (may be < 0 or > 1)


class Supervisor:
    def __init__(self, model: ThermalModel, t_set_c: float, gamma: float = 0.15) -> None:
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"supervisor gamma={gamma} must be in (0, 1]")
        self.model = model
        self.t_set_c = float(t_set_c)
        self.gamma = float(gamma)
        a1, a3, g = model.a1, model.a3, gamma
        self.t_set_shifted_c = (1.0 / g - a1 * (1.0 - g) / g) * self.t_set_c - a3 * (1.0 - g) / g

    def u_star(self, temp_c: float) -> float:
        m = self.model
        return (self.t_set_shifted_c - m.a1 * temp_c - m.a3) / m.a2

    def limit(self, temp_c: float, u_hat: float) -> SupervisedDuty:
        u_max = self.gamma * self.u_star(temp_c)
        u = min(u_hat, u_max)
        u = min(1.0, max(0.0, u))
        return SupervisedDuty(duty=u, limited=u < min(1.0, max(0.0, u_hat)), u_max=u_max)

    def duty(self, temp_c: float, u_hat: float) -> tuple[float, bool]:
        """(duty, limited) of ``limit``, for the control loop: the same arithmetic, no object built.

        The conditional expressions are min/max spelled out (first argument kept unless the second is
        strictly smaller/larger), so NaN and -0.0 come out exactly as from ``limit``.
        """
        m = self.model
        u_max = self.gamma * ((self.t_set_shifted_c - m.a1 * temp_c - m.a3) / m.a2)
        u = u_max if u_max < u_hat else u_hat
        u = u if u > 0.0 else 0.0
        u = u if u < 1.0 else 1.0
        cap = u_hat if u_hat > 0.0 else 0.0
        cap = cap if cap < 1.0 else 1.0
        return u, u < cap

    def to_dict(self) -> dict:
        return {"t_set_c": self.t_set_c, "gamma": self.gamma, "t_set_shifted_c": self.t_set_shifted_c}
