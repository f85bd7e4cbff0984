"""The numeric ranges a trial's inputs must lie in: one place for the CLI, the TUI, the loop and the checks."""

from __future__ import annotations

#: T_SET must lie above this (degC): the C1 cool-down ends at 35 degC, a setpoint must clear it.
T_SET_MIN_C = 40.0
#: The highest T_SET accepted by default, and the loop's absolute cut-off (degC).
DEFAULT_HARD_LIMIT_C = 250.0
#: The supervisor's discount gamma lies in (GAMMA_MIN, GAMMA_MAX].
GAMMA_MIN, GAMMA_MAX = 0.0, 1.0
