"""Every user-facing number defined once (name, unit, range, default, help): one table shared by the CLI's flags,
the TUI's fields, the loop and the importers.

A value outside its range, NaN or infinite is refused before anything is opened, heated or written.
The temperature limits never exceed the firmware's latched cut-off (250 degC, firmware/PROTOCOL.md):
a host limit above it would only pretend to protect the wire.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from .errors import SmatuiError

FIRMWARE_CUTOFF_C = 250.0
#: T_SET must lie above this (degC): the C1 cool-down ends at 35 degC, a setpoint must clear it.
T_SET_MIN_C = 40.0
#: The highest T_SET accepted by default, and the loop's absolute cut-off (degC): the firmware's.
DEFAULT_HARD_LIMIT_C = FIRMWARE_CUTOFF_C
#: The supervisor's discount gamma lies in (GAMMA_MIN, GAMMA_MAX].
GAMMA_MIN, GAMMA_MAX = 0.0, 1.0


class LimitError(SmatuiError, ValueError):
    """A number outside its range (one line that says the range and why)."""


@dataclass(frozen=True)
class Parameter:
    """One user-facing number, defined once: its name, unit, range, usual default and help.

    The command line (``cli.common.add_param``), the TUI's fields (``tui.fields``) and every check below read
    it; ``Limit`` is the same class under the name older importers use.
    """

    name: str
    unit: str
    low: float
    high: float
    why: str
    integer: bool = False
    low_open: bool = False  # the low bound itself is refused (e.g. T_SET must be above 40 degC)
    default: float | None = None  # the usual value; None: no default (required, or the caller decides)
    help: str = ""  # what the number is, one short phrase (the CLI's --help and the TUI's hints)

    def _num(self, x: float) -> str:
        return str(int(x)) if self.integer else f"{x:g}"  # 4294967295, not 4.29497e+09

    def format_value(self, x: float) -> str:
        """A value of this parameter as typed: '140', '0.15', '4294967295'."""
        return self._num(x)

    def describe(self) -> str:
        lo = f"above {self._num(self.low)}" if self.low_open else self._num(self.low)
        unit = f" {self.unit}" if self.unit else ""
        if self.low_open:
            return f"{lo} and at most {self._num(self.high)}{unit}"
        return f"{lo} to {self._num(self.high)}{unit}"

    def default_text(self) -> str:
        """The default as typed in a form ('140', '0.15'); '' when there is none."""
        return "" if self.default is None else self.format_value(self.default)


Limit = Parameter

_T_SET_WHY = "above the 35 degC cool-down target, at most the hard limit (the firmware cut-off)"

_TABLE = (
    Parameter(
        "t_set_c",
        "degC",
        T_SET_MIN_C,
        FIRMWARE_CUTOFF_C,
        _T_SET_WHY,
        low_open=True,
        default=140.0,
        help="temperature limit T_SET",
    ),
    Parameter(
        "hard_limit_c",
        "degC",
        T_SET_MIN_C,
        FIRMWARE_CUTOFF_C,
        "the host's hard limit; above the firmware cut-off it would protect nothing",
        default=DEFAULT_HARD_LIMIT_C,
        help="highest T_SET accepted",
    ),
    Parameter(
        "temp_limit_c",
        "degC",
        40.0,
        FIRMWARE_CUTOFF_C,
        "calibration's conservative limit; the firmware cuts off at 250 degC",
        default=110.0,
        help="ceiling the calibration run holds the wire under",
    ),
    Parameter(
        "cycles",
        "",
        1,
        100_000,
        "heating cycles of one run, a positive whole number; 100 in the paper",
        integer=True,
        default=100,
        help="heating cycles",
    ),
    Parameter(
        "lift_cycles",
        "",
        0,
        10_000,
        "validation-lift cycles; 0 skips the lift",
        integer=True,
        default=50,
        help="cycles of the validation lift",
    ),
    Parameter("cycle_number", "", 1, 10_000_000, "a cycle number in an imported file", integer=True),
    Parameter("cycle_index", "", 0, 10_000_000, "a time series' cycle column; 0 before the first cycle", integer=True),
    Parameter(
        "minutes",
        "min",
        0.5,
        24 * 60.0,
        "length of a random-PWM calibration run",
        default=10.0,
        help="length of the random-PWM run",
    ),
    Parameter("duty", "", 0.0, 1.0, "a PWM duty is a fraction of full power"),
    Parameter(
        "duty_max",
        "",
        0.01,
        1.0,
        "highest random duty, a fraction of full power",
        default=0.6,
        help="highest random duty",
    ),
    Parameter(
        "switch_s",
        "s",
        0.2,
        600.0,
        "hold of one random duty level: at least one control period",
        default=1.0,
        help="hold of one duty level",
    ),
    Parameter(
        "gamma",
        "",
        0.001,
        1.0,
        "supervisor discount; 0.15 in the paper",
        default=0.15,
        help="supervisor discount gamma",
    ),
    Parameter(
        "speed",
        "x real time",
        0.01,
        1_000_000.0,
        "simulated rig speed: a positive multiple of real time",
        help="simulated rig only: 'max' or N times real time",
    ),
    Parameter(
        "jobs",
        "",
        1,
        1_000_000,
        "worker processes; more than the cores are capped at the core count",
        integer=True,
        default=2,
        help="trials run side by side",
    ),
    Parameter("seed", "", 0, 2**32 - 1, "random seeds are 32-bit", integer=True, default=0, help="random seed"),
    Parameter(
        "channel",
        "",
        0,
        15,
        "wire (channel) index; the rig says how many it has",
        integer=True,
        default=0,
        help="wire (channel) to drive",
    ),
    Parameter(
        "room_temp_c",
        "degC",
        -100.0,
        FIRMWARE_CUTOFF_C,
        "the air around the rig (a laboratory is near 20 degC); the calibration's checks judge it",
        help="room temperature to check the fitted T_amb against",
    ),
    Parameter(
        "tag_size_mm", "mm", 1.0, 1000.0, "edge of the AprilTag's black square", help="edge of the tag's black square"
    ),
    Parameter("tag_id", "", 0, 586, "tag36h11 has ids 0-586", integer=True, help="track this tag id"),
    Parameter(
        "quad_decimate",
        "",
        1.0,
        8.0,
        "AprilTag detector decimation; the library crashes far outside this",
        default=2.0,
        help="detector decimation: 1.0 is slower and finds smaller tags",
    ),
    Parameter("quad_sigma", "px", 0.0, 10.0, "AprilTag detector blur", default=0.0, help="detector blur"),
    Parameter(
        "detector_threads", "", 1, 64, "AprilTag detector threads", integer=True, default=1, help="detector threads"
    ),
    Parameter("board_corners", "", 2, 50, "inner corners along one side of the checkerboard", integer=True),
    Parameter("square_mm", "mm", 0.5, 500.0, "edge of one checkerboard square", help="edge of one square"),
    Parameter(
        "every",
        "frames",
        1,
        100_000,
        "use every Nth video frame",
        integer=True,
        default=10,
        help="videos: use every Nth frame",
    ),
    Parameter("force_n", "N", -1000.0, 1000.0, "load-cell force of a bench rig"),
    Parameter(
        "span_c",
        "degC",
        0.0,
        FIRMWARE_CUTOFF_C - T_SET_MIN_C,
        "a temperature step or width inside the T_SET range",
        low_open=True,
    ),
    Parameter("trials", "", 1, 1000, "fatigue trials of one campaign; the paper ran 14", integer=True),
    Parameter("extension_share", "", 0.0, 2.0, "extra cycles of an unsettled trial, a share of its planned cycles"),
)

LIMITS: dict[str, Parameter] = {limit.name: limit for limit in _TABLE}


def max_jobs() -> int:
    """Worker processes worth starting: one per core."""
    return max(1, os.cpu_count() or 1)


def check(name: str, value, what: str | None = None):
    """``value`` if it is a finite number in the named range (an int for integer limits), else LimitError.

    ``what`` names the input in the message (e.g. '--hard-limit'); '' leaves it out (argparse adds it).
    """
    limit = LIMITS[name]
    what = name if what is None else what
    lead = f"{what} " if what else ""
    unit = f" {limit.unit}" if limit.unit else ""
    if isinstance(value, str) and not value.isascii():
        raise LimitError(_not_ascii(lead, value))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise LimitError(f"{lead}must be a number, not {value!r}") from None
    if not math.isfinite(value):
        raise LimitError(f"{lead}must be a finite number, not {value}: use {limit.describe()}; {limit.why}")
    if limit.integer:
        if value != int(value):
            raise LimitError(f"{lead}must be a whole number, not {value:g}")
        value = int(value)
    too_low = value <= limit.low if limit.low_open else value < limit.low
    if too_low or value > limit.high:
        raise LimitError(f"{lead}{limit._num(value)}{unit} is out of range: use {limit.describe()}; {limit.why}")
    return value


def parse(name: str, text: str, what: str | None = None):
    """A typed-in value (TUI form, CSV cell, command line) checked against its range."""
    limit = LIMITS[name]
    what = name if what is None else what
    s = str(text).strip()
    if not s.isascii():  # float('٣') is 3.0 and int('²') raises: only the digits 0-9 are a number here
        raise LimitError(_not_ascii(f"{what} " if what else "", s))
    try:
        value = int(s) if limit.integer else float(s)
    except ValueError:
        try:
            value = float(s)  # '1e3' for an integer, or 'nan'/'inf' reported as such below
        except ValueError:
            kind = "a whole number" if limit.integer else "a number"
            raise LimitError(f"{what + ' ' if what else ''}must be {kind}, not {s[:30]!r}") from None
    return check(name, value, what)


def _not_ascii(lead: str, text: str) -> str:
    return f"{lead}must be written with the digits 0-9, not {text[:30]!r}"


def table_markdown() -> str:
    """The table as Markdown (for the README)."""
    rows = ["| name | unit | range | default | why |", "|---|---|---|---|---|"]
    rows += [f"| `{lim.name}` | {lim.unit} | {lim.describe()} | {lim.default_text()} | {lim.why} |" for lim in _TABLE]
    return "\n".join(rows)
