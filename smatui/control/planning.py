"""How long a cycle will take, by running the generator against the thermal model (no rig).

The generators' own ``expected_cycle_s`` is a rule of thumb (30 % high for C1 at 140 degC on the
simulated bundle); the model knows how fast this wire heats and cools, so the plan uses it when there
is one. Live, the screens estimate from the cycles already run instead.
"""

from __future__ import annotations

import math

from ..core.model import ThermalModel
from .generators import make_generator
from .supervisor import Supervisor

MAX_PLAN_S = 3600.0  # a cycle the model says never ends falls back to the rule of thumb


def planned_cycle_s(
    controller: str, t_set_c: float, model: ThermalModel | None, start_temp_c: float | None = None, **generator_params
) -> float:
    """Seconds one cycle of ``controller`` takes on a wire following ``model`` (from ``start_temp_c``,
    default the model's ambient temperature)."""
    gen = make_generator(controller, t_set_c, 2, **generator_params)
    fallback = gen.expected_cycle_s()
    if model is None:
        return fallback
    supervisor = Supervisor(model, t_set_c)  # the run holds T_SET under it, so the plan does too
    temp = model.t_amb_c if start_temp_c is None else float(start_temp_c)
    dt = model.dt_s
    for k in range(int(MAX_PLAN_S / dt)):
        t = k * dt
        step = gen.step(t, temp)
        if step.completed_cycle is not None:
            return t
        if step.done or step.timeout:
            break
        temp = model.predict(temp, supervisor.limit(temp, step.u_hat).duty)
        if not math.isfinite(temp):
            break
    return fallback
