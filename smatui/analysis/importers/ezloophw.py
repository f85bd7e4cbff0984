"""Importer for the lab's own logger format, ``ezloophw`` (see FACTS.md).

Layout: line 1 ``ezloophw-py logger started on:,<date>``; line 2 ``ctrl_params:,<Python dict literal>``
(parsed with ``ast.literal_eval``, never ``eval``); line 3 column names; then one row per 200 ms.
``pwm_duty_limb{i}_{fwd,rev}`` is the applied duty of one wire, ``unconstrained_pwm_duty_lim{i}_{dir}``
its request before the supervisor, ``MCPtemp_0..3`` the thermocouples, ``tagid_x_NNN``/``tagid_y_NNN``
AprilTag pixel centres (0.0 = tag not seen, imported as NaN).

Time: ``t_s`` is the ``Timestamp`` column (ms since midnight, unwrapped across midnight) minus its first
value; the ``Test time`` column stays in ``data``. An incomplete final row (logger stopped mid-write) is
dropped with a warning; an incomplete row elsewhere is an error.

Which thermocouple follows which heater is not written in the file, so it is found from the data
(``detect_mapping``): a wire is *driven* when its applied duty is ever > 0; a channel is *heated* when it
rises at least ``MIN_RISE_C`` above its starting value. For each heated channel, its temperature rise
over the next 0.8 s is regressed on every driven wire's duty (averaged over 0.8 s, delayed by 0-3 s,
the delay with the best fit kept) plus the channel's own temperature (cooling) and a constant. Fitting
all wires at once keeps a wire that was on at the same time as another from taking its neighbour's
channel. The t-statistic of each wire's coefficient is its score; wires and channels are then paired
one-to-one to maximise the total score (``scipy.optimize.linear_sum_assignment``), and a pair counts
only with a positive coefficient and a score of at least ``MIN_SCORE``. A user mapping overrides the
detection for the wires it names.
"""

from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from smatui.analysis.importers.common import ImportFormatError, WireMappingError, csv_rows, parse_float, read_text_lines
from smatui.analysis.importers.timeseries import TimeSeries, derive_cycles

MAGIC = "ezloophw-py logger started on:"
PARAMS_KEY = "ctrl_params:"
TIMESTAMP = "Timestamp (millisec since midnight today)"
TEST_TIME = "Test time"
MIN_RISE_C = 5.0
MIN_SCORE = 5.0
_PWM = re.compile(r"^pwm_duty_limb(\d+)_(fwd|rev)$")
_NOMINAL = re.compile(r"^unconstrained_pwm_duty_limb?(\d+)_(fwd|rev)$")
_TEMP = re.compile(r"^MCPtemp_(\d+)$")
_TAG = re.compile(r"^tagid_([xy])_(\d+)$")
_DAY_MS = 86_400_000


@dataclass(frozen=True)
class ChannelMatch:
    channel: str  # e.g. 'MCPtemp_1'
    score: float  # t-statistic of the duty coefficient (nan for an override)
    lag_s: float  # delay with the best fit (nan for an override)
    source: str  # 'detected' or 'override'


@dataclass(eq=False)
class WireSeries:
    """One driven wire of an ezloophw log, with the thermocouple found to follow it."""

    wire: str  # 'limb0_fwd'
    pwm_column: str
    temp_column: str
    mapping: ChannelMatch
    t_s: np.ndarray
    temp_c: np.ndarray
    duty: np.ndarray  # applied (after the supervisor), 0..1
    duty_nominal: np.ndarray | None  # unconstrained request, 0..1
    temp_limit_c: np.ndarray | None
    u_setpoint: np.ndarray | None  # signed limb setpoint (negative drives 'rev')
    tags: dict[int, tuple[np.ndarray, np.ndarray]]  # tag id -> (x_px, y_px), NaN when not seen
    params: dict
    started: str
    source: str

    def to_timeseries(self) -> TimeSeries:
        """As a TimeSeries for a session: no load cell in this format, so force is NaN; cycles derived from duty."""
        cycle, phase = derive_cycles(self.t_s, self.duty, self.duty_nominal)
        return TimeSeries(
            self.t_s,
            self.temp_c,
            np.full(self.t_s.size, np.nan),
            self.duty,
            self.duty_nominal,
            cycle,
            phase,
            "derived",
            self.source,
        )


@dataclass(eq=False)
class EzloopLog:
    path: str
    started: str
    started_at: datetime | None
    params: dict
    columns: list[str]
    data: dict[str, np.ndarray]
    t_s: np.ndarray
    warnings: list[str] = field(default_factory=list)

    @property
    def pwm_columns(self) -> dict[str, str]:
        """{wire: applied-duty column} for every wire in the header."""
        return {f"limb{m[1]}_{m[2]}": c for c in self.columns if (m := _PWM.match(c))}

    @property
    def temp_columns(self) -> list[str]:
        return [c for c in self.columns if _TEMP.match(c)]

    def driven_wires(self) -> list[str]:
        return [w for w, c in self.pwm_columns.items() if np.nanmax(self.data[c], initial=0.0) > 0]

    def tags(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        ids = sorted({int(m[2]) for c in self.columns if (m := _TAG.match(c))})
        return {
            i: (self.data[f"tagid_x_{i}"], self.data[f"tagid_y_{i}"])
            for i in ids
            if f"tagid_x_{i}" in self.data and f"tagid_y_{i}" in self.data
        }

    def wire_series(self, mapping: dict | None = None) -> list[WireSeries]:
        """One WireSeries per driven wire; ``mapping`` overrides detection ({wire: channel})."""
        found = resolve_mapping(self, mapping)
        nominal = {f"limb{m[1]}_{m[2]}": c for c in self.columns if (m := _NOMINAL.match(c))}
        out = []
        for wire, match in found.items():
            limb = int(_PWM.match(self.pwm_columns[wire])[1])
            out.append(
                WireSeries(
                    wire,
                    self.pwm_columns[wire],
                    match.channel,
                    match,
                    self.t_s,
                    self.data[match.channel],
                    self.data[self.pwm_columns[wire]],
                    self.data.get(nominal.get(wire, "")),
                    self.data.get("temp_limit"),
                    self.data.get(f"u_setpoint_limb{limb}"),
                    self.tags(),
                    self.params,
                    self.started,
                    self.path,
                )
            )
        return out


def is_ezloophw(path) -> bool:
    """True when the file's first line is an ezloophw banner (cheap sniff for format dispatch)."""
    try:
        with open(path, "rb") as fh:
            head = fh.readline(200)
    except OSError:
        return False
    return head.lstrip(b"\xef\xbb\xbf").startswith(MAGIC.encode())


def _parse_params(path, line: str) -> dict:
    if not line.startswith(PARAMS_KEY):
        raise ImportFormatError(path, 2, f"expected '{PARAMS_KEY},{{...}}', found {line[:30]!r}")
    literal = line[len(PARAMS_KEY) :].lstrip(",").strip()
    if len(literal) >= 2 and literal[0] == literal[-1] == '"':  # written through a CSV writer
        literal = literal[1:-1].replace('""', '"')
    try:
        params = ast.literal_eval(literal)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError) as exc:
        raise ImportFormatError(path, 2, f"ctrl_params is not a Python literal ({type(exc).__name__})") from None
    if not isinstance(params, dict):
        raise ImportFormatError(path, 2, f"ctrl_params is a {type(params).__name__}, expected a dict")
    return params


def read_ezloophw(path) -> EzloopLog:
    """Parse an ezloophw CSV log; malformed content raises ImportFormatError naming the line."""
    lines = read_text_lines(path)
    if not lines or not lines[0].startswith(MAGIC):
        raise ImportFormatError(path, 1, f"not an ezloophw log: line 1 should start with '{MAGIC}'")
    started = lines[0][len(MAGIC) :].lstrip(",").strip()
    try:
        started_at = datetime.strptime(started, "%Y-%m-%d_%H%M%S")
    except ValueError:
        started_at = None
    if len(lines) < 3:
        raise ImportFormatError(path, len(lines) + 1, "file ends before the column-name line (line 3)")
    params = _parse_params(path, lines[1])
    header = [c.strip() for c in lines[2].split(",")]
    if len(set(header)) != len(header):
        dup = next(c for c in header if header.count(c) > 1)
        raise ImportFormatError(path, 3, f"column '{dup}' appears twice")
    if TIMESTAMP not in header and TEST_TIME not in header:
        raise ImportFormatError(path, 3, f"no time column ('{TIMESTAMP}' or '{TEST_TIME}')")
    if not any(_PWM.match(c) for c in header):
        raise ImportFormatError(path, 3, "no pwm_duty_limb<i>_<fwd|rev> column")
    if not any(_TEMP.match(c) for c in header):
        raise ImportFormatError(path, 3, "no MCPtemp_<n> column")
    rows = list(csv_rows(path, lines[3:], 4))
    warnings = []
    if rows and len(rows[-1][1]) < len(header):
        warnings.append(f"line {rows[-1][0]}: incomplete last row dropped (logger stopped mid-write?)")
        rows = rows[:-1]
    if not rows:
        raise ImportFormatError(path, 4, "no data rows")
    values = np.empty((len(rows), len(header)))
    for r, (lineno, cells) in enumerate(rows):
        if len(cells) != len(header):
            raise ImportFormatError(path, lineno, f"{len(cells)} fields, the header (line 3) has {len(header)}")
        for c, cell in enumerate(cells):
            values[r, c] = parse_float(path, lineno, header[c], cell)
    data = {name: values[:, i].copy() for i, name in enumerate(header)}
    for name, col in data.items():
        if _TAG.match(name):
            col[col == 0.0] = np.nan  # 0.0 means "tag not seen", not a position
        elif _PWM.match(name) or _NOMINAL.match(name):
            bad = np.flatnonzero(~((col >= 0) & (col <= 1)))
            if bad.size:
                raise ImportFormatError(path, rows[bad[0]][0], f"{name} {col[bad[0]]:g} is outside 0..1")
    t_s = _time_axis(path, data, rows)
    return EzloopLog(str(Path(path)), started, started_at, params, header, data, t_s, warnings)


def _time_axis(path, data, rows) -> np.ndarray:
    if TIMESTAMP in data:
        ms = data[TIMESTAMP]
        if not np.all(np.isfinite(ms)):
            i = int(np.flatnonzero(~np.isfinite(ms))[0])
            raise ImportFormatError(path, rows[i][0], "timestamp is missing")
        step = np.diff(ms)
        step = np.where(step < -_DAY_MS / 2, step + _DAY_MS, step)  # the log ran past midnight
        if np.any(step <= 0):
            i = int(np.flatnonzero(step <= 0)[0]) + 1
            raise ImportFormatError(path, rows[i][0], "timestamp does not increase")
        return np.concatenate(([0.0], np.cumsum(step))) / 1000.0
    t = data[TEST_TIME]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        i = int(np.flatnonzero(~np.isfinite(t) | np.concatenate(([False], np.diff(t) < 0)))[0])
        raise ImportFormatError(path, rows[i][0], "test time is missing or goes backwards")
    return t - t[0]


# ---------------------------------------------------------------- which thermocouple follows which wire


def _channel_scores(
    temp: np.ndarray, duties: np.ndarray, dt_s: float, window_s: float = 0.8, max_lag_s: float = 3.0
) -> tuple[np.ndarray, np.ndarray, float]:
    """(coefficients, t-statistics, best lag in s) of each wire's duty in one channel's heating regression."""
    h = max(1, int(round(window_s / dt_s)))
    n = temp.size
    best = None
    for lag in range(0, int(round(max_lag_s / dt_s)) + 1):
        k = np.arange(lag + h, n - h)
        if k.size < duties.shape[1] + 10:
            break
        y = temp[k + h] - temp[k]
        avg = np.mean([duties[k - lag + j] for j in range(h)], axis=0)  # duty over the h steps before k-lag+h
        x = np.column_stack((avg, temp[k] - np.nanmin(temp), np.ones(k.size)))
        ok = np.isfinite(y) & np.all(np.isfinite(x), axis=1)
        x, y = x[ok], y[ok]
        if y.size <= x.shape[1] + 2:
            continue
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        resid = y - x @ coef
        dof = y.size - x.shape[1]
        s2 = float(resid @ resid) / dof
        ss_tot = float(np.sum((y - y.mean()) ** 2))
        r2 = 1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else 0.0
        try:
            cov = s2 * np.linalg.inv(x.T @ x)
        except np.linalg.LinAlgError:
            continue
        se = np.sqrt(np.clip(np.diag(cov), 1e-30, None))
        if best is None or r2 > best[0]:
            best = (r2, coef[: duties.shape[1]], coef[: duties.shape[1]] / se[: duties.shape[1]], round(lag * dt_s, 3))
    if best is None:
        z = np.zeros(duties.shape[1])
        return z, z, math.nan
    return best[1], best[2], best[3]


def detect_mapping(
    log: EzloopLog, wires: list[str] | None = None, channels: list[str] | None = None
) -> dict[str, ChannelMatch]:
    """{wire: ChannelMatch} for the driven wires whose thermocouple is found (see module docstring)."""
    from scipy.optimize import linear_sum_assignment

    wires = log.driven_wires() if wires is None else wires
    channels = log.temp_columns if channels is None else channels
    heated = []
    for ch in channels:
        t = log.data[ch]
        if np.isfinite(t).any() and np.nanmax(t) - np.nanmedian(t[: max(5, t.size // 50)]) >= MIN_RISE_C:
            heated.append(ch)
    if not wires or not heated:
        return {}
    dt_s = float(np.median(np.diff(log.t_s))) if log.t_s.size > 1 else 0.2
    duties = np.column_stack([np.nan_to_num(log.data[log.pwm_columns[w]]) for w in wires])
    score = np.zeros((len(wires), len(heated)))
    coef = np.zeros_like(score)
    lags = np.zeros(len(heated))
    for j, ch in enumerate(heated):
        coef[:, j], score[:, j], lags[j] = _channel_scores(log.data[ch], duties, dt_s)
    gain = np.where(coef > 0, score, 0.0)
    rows, cols = linear_sum_assignment(-gain)
    return {
        wires[i]: ChannelMatch(heated[j], float(score[i, j]), float(lags[j]), "detected")
        for i, j in zip(rows, cols)
        if coef[i, j] > 0 and score[i, j] >= MIN_SCORE
    }


def parse_mapping(text: str) -> dict[str, str]:
    """'limb0_fwd=MCPtemp_1,limb1_fwd=2' -> {'limb0_fwd': 'MCPtemp_1', 'limb1_fwd': 'MCPtemp_2'} (for a CLI option)."""
    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        wire, sep, ch = part.partition("=")
        if not sep or not wire.strip() or not ch.strip():
            raise WireMappingError(f"bad mapping {part!r}: write WIRE=CHANNEL, e.g. limb0_fwd=MCPtemp_1")
        out[wire.strip()] = ch.strip()
    return out


def normalize_wire(log: EzloopLog, wire: str) -> str:
    w = str(wire).strip()
    w = w[len("pwm_duty_") :] if w.startswith("pwm_duty_") else w
    if w not in log.pwm_columns:
        raise WireMappingError(f"unknown wire {wire!r}; this log has {', '.join(log.pwm_columns)}")
    return w


def normalize_channel(log: EzloopLog, ch) -> str:
    c = str(ch).strip()
    c = f"MCPtemp_{c}" if c.isdigit() else c
    if c not in log.temp_columns:
        raise WireMappingError(f"unknown thermocouple {ch!r}; this log has {', '.join(log.temp_columns)}")
    return c


def resolve_mapping(log: EzloopLog, override: dict | None = None) -> dict[str, ChannelMatch]:
    """Mapping for every driven wire: the override's pairs first, detection for the rest.

    Raises WireMappingError when a driven wire has no thermocouple, or an override is invalid.
    """
    fixed = {
        normalize_wire(log, w): ChannelMatch(normalize_channel(log, c), math.nan, math.nan, "override")
        for w, c in (override or {}).items()
    }
    used = [m.channel for m in fixed.values()]
    if len(set(used)) != len(used):
        raise WireMappingError("the mapping gives one thermocouple to two wires")
    driven = log.driven_wires()
    rest = [w for w in driven if w not in fixed]
    found = detect_mapping(log, rest, [c for c in log.temp_columns if c not in used]) if rest else {}
    missing = [w for w in rest if w not in found]
    if missing:
        raise WireMappingError(
            f"no thermocouple follows {', '.join(missing)} in {Path(log.path).name}; "
            "give the mapping, e.g. " + ",".join(f"{w}=MCPtemp_N" for w in missing)
        )
    merged = {**fixed, **found}
    return {w: merged[w] for w in list(fixed) + rest}
