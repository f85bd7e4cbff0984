"""Importers on small fixtures, malformed files included, and the lab's own logs when present."""

import math
from pathlib import Path

import numpy as np
import pytest

from smatui.analysis.importers import (
    ImportFormatError,
    WireMappingError,
    derive_cycles,
    is_ezloophw,
    parse_mapping,
    read_calibration,
    read_calibration_csv,
    read_ezloophw,
    read_percycle_csv,
    read_timeseries_csv,
)
from smatui.analysis.report import analyse
from smatui.core.errors import SmatuiError
from smatui.core.phases import PHASE_COOL, PHASE_HEAT, PHASE_IDLE

FIX = Path(__file__).parent / "fixtures"
SHARED_DATA = Path(__file__).parents[2].parent / "shared" / "data"


def write(tmp_path, text, name="f.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def expect_error(path, reader, line, fragment):
    with pytest.raises(ImportFormatError) as info:
        reader(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert info.value.line == line, msg
    assert fragment in msg, msg
    assert isinstance(info.value, SmatuiError) and isinstance(info.value, ValueError)
    assert not isinstance(info.value, ImportError)  # a bad file is not a missing module
    return msg


# ---------------------------------------------------------------- per-cycle CSV


def test_percycle_fixture_groups_trials_and_feeds_the_report():
    trials = read_percycle_csv(FIX / "percycle_small.csv")
    assert [(t.controller, t.t_set_c, t.bundle) for t in trials] == [("C1", 140.0, "B01"), ("C2", 160.0, "B02")]
    assert trials[0].cycles.tolist() == list(range(1, 13))
    assert trials[0].f_max_n[0] == pytest.approx(1.9685)
    assert trials[0].session == "percycle_small:C1-140C-B01"
    rep = analyse(trials)
    assert all(ta.fit.has_fit for ta in rep.trials)  # 12 cycles: a fit, though one trial has not settled
    assert all(1.45 < ta.fit.f_inf_n < 1.55 for ta in rep.trials)


def test_percycle_without_bundle_and_with_missing_values(tmp_path):
    p = write(tmp_path, "Controller, T_SET_C ,cycle,f_max_n\nc1,140,2,1.5\nc1,140,1,1.6\nc1,140,3,\nC2,150,1,nan\n")
    trials = read_percycle_csv(p)
    assert [(t.controller, t.t_set_c, t.bundle) for t in trials] == [("C1", 140.0, None), ("C2", 150.0, None)]
    assert trials[0].cycles.tolist() == [1, 2, 3]  # sorted by cycle
    assert trials[0].f_max_n[:2].tolist() == [1.6, 1.5] and math.isnan(trials[0].f_max_n[2])


@pytest.mark.parametrize(
    "text,line,fragment",
    [
        ("", 1, "file is empty"),
        ("controller,t_set_c,cycle\nC1,140,1\n", 1, "lacks column(s) f_max_n"),
        ("controller,t_set_c,cycle,f_max_n\n", 1, "no data rows"),
        ("controller,t_set_c,cycle,f_max_n\nC1,140,1,1.5\nC1,140,2,1,5\n", 3, "5 fields, the header has 4"),
        ("controller,t_set_c,cycle,f_max_n\nC1,140,1,1.5\nC1,hot,2,1.5\n", 3, "'t_set_c' is not a number: 'hot'"),
        ("controller,t_set_c,cycle,f_max_n\nC1,140,1.5,1.5\n", 2, "cycle 1.5 is not a whole number"),
        ("controller,t_set_c,cycle,f_max_n\nC1,140,0,1.5\n", 2, "cycle 0 is not a whole number >= 1"),
        (
            "controller,t_set_c,cycle,f_max_n\nC1,140,1,1.5\n\nC1,140,1,1.4\n",
            4,
            "cycle 1 of C1 at 140 degC appears twice",
        ),
        ("controller,t_set_c,cycle,f_max_n\n,140,1,1.5\n", 2, "'controller' is empty"),
        ("controller,t_set_c,cycle,f_max_n\nC1,,1,1.5\n", 2, "'t_set_c' is empty"),
        ("controller,t_set_c,cycle,f_max_n\nC1,140,1,inf\n", 2, "'f_max_n' is infinite"),
        ("controller,t_set_c,cycle,cycle,f_max_n\nC1,140,1,1,1.5\n", 1, "'cycle' appears twice"),
    ],
)
def test_percycle_malformed(tmp_path, text, line, fragment):
    expect_error(write(tmp_path, text), read_percycle_csv, line, fragment)


def test_binary_file_names_its_line(tmp_path):
    p = tmp_path / "x.csv"
    p.write_bytes(b"controller,t_set_c,cycle,f_max_n\nC1,140,1,1.5\n\xff\xfe\x00junk\n")
    expect_error(p, read_percycle_csv, 3, "not a UTF-8 text file")


# ---------------------------------------------------------------- raw time series


def test_timeseries_fixture_derives_cycles_from_nominal_duty():
    ts = read_timeseries_csv(FIX / "timeseries_small.csv", merge_gap_s=0.5)
    assert len(ts) == 27 and ts.cycle_source == "derived"
    assert ts.cycle.tolist() == [0] * 3 + [1] * 12 + [2] * 12
    assert ts.phase.tolist() == [PHASE_IDLE] * 3 + ([PHASE_HEAT] * 6 + [PHASE_COOL] * 6) * 2
    assert math.isnan(ts.force_n[20]) and ts.duty_nominal is not None


def test_applied_duty_gap_shorter_than_merge_gap_stays_one_cycle():
    t = np.arange(30) * 1.0
    duty = np.zeros(30)
    duty[2:8] = 0.5
    duty[4:6] = 0.0  # supervisor held the limit for 2 s
    duty[20:25] = 0.5
    cycle, phase = derive_cycles(t, duty, merge_gap_s=5.0)
    assert cycle[:2].tolist() == [0, 0] and set(cycle[2:20]) == {1} and set(cycle[20:]) == {2}
    assert (phase[2:8] == PHASE_HEAT).all() and (phase[8:20] == PHASE_COOL).all()
    cycle, _ = derive_cycles(t, duty, merge_gap_s=1.0)
    assert cycle.max() == 3  # a shorter merge gap splits it


def test_timeseries_with_cycle_column(tmp_path):
    p = write(
        tmp_path,
        "t_s,temp_c,force_n,duty,cycle\n0,30,0.1,0,0\n0.2,40,0.2,0.5,1\n0.4,50,0.3,0,1\n"
        "0.6,60,0.4,0.5,1\n0.8,50,0.3,0,1\n1.0,45,0.2,0.5,2\n1.2,40,0.2,0,2\n",
    )
    ts = read_timeseries_csv(p)
    assert ts.cycle_source == "column" and ts.cycle.tolist() == [0, 1, 1, 1, 1, 2, 2]
    assert ts.phase.tolist() == [PHASE_IDLE, PHASE_HEAT, PHASE_HEAT, PHASE_HEAT, PHASE_COOL, PHASE_HEAT, PHASE_COOL]
    assert ts.duty_nominal is None


@pytest.mark.parametrize(
    "body,line,fragment",
    [
        ("0,30,0.1,0\n0.2,30,0.1,1.5\n", 3, "duty 1.5 is outside 0..1"),
        ("0,30,0.1,0\n0.2,30,0.1,50\n", 3, "give duty as a fraction"),
        ("0,30,0.1,0\n0.2,30,0.1,0\n0.2,30,0.1,0\n", 4, "t_s 0.2 does not increase"),
        ("0,30,0.1,0\n,30,0.1,0\n", 3, "'t_s' is empty"),
        ("0,30,0.1,0\n0.2,30,0.1\n", 3, "3 fields, the header has 4"),
        ("0,30,0.1,0\n0.2,30,abc,0\n", 3, "'force_n' is not a number"),
        ("0,30,0.1,0\n", 1, "fewer than two data rows"),
    ],
)
def test_timeseries_malformed(tmp_path, body, line, fragment):
    expect_error(write(tmp_path, "t_s,temp_c,force_n,duty\n" + body), read_timeseries_csv, line, fragment)


def test_timeseries_bad_cycle_column(tmp_path):
    p = write(tmp_path, "t_s,temp_c,force_n,duty,cycle\n0,30,0.1,0,1\n0.2,30,0.1,0,0\n")
    expect_error(p, read_timeseries_csv, 3, "lower than the row before")
    p = write(tmp_path, "t_s,temp_c,force_n,duty\n0,30,0.1,0\n", "hdr.csv")
    p.write_text("time,temp_c,force_n,duty\n0,30,0.1,0\n")
    expect_error(p, read_timeseries_csv, 1, "lacks column(s) t_s")


# ---------------------------------------------------------------- calibration CSV


def test_calibration_csv_fixture():
    cal = read_calibration_csv(FIX / "calibration_small.csv")
    assert cal.t_s.size == cal.temp_c.size == cal.duty.size == 12
    assert cal.duty.max() == 0.9 and cal.source == "csv"
    assert read_calibration(FIX / "calibration_small.csv").t_s.size == 12


@pytest.mark.parametrize(
    "text,line,fragment",
    [
        ("t_s,temp_c\n0,1\n", 1, "lacks column(s) duty"),
        ("t_s,temp_c,duty\n0,25,0\n0.2,25,-0.1\n", 3, "duty -0.1 is outside 0..1"),
        ("t_s,temp_c,duty\n0,25,0\n0.2,25,0\n0.1,25,0\n", 4, "does not increase"),
        ("t_s,temp_c,duty\n0,25,x\n0.2,25,0\n", 2, "'duty' is not a number"),
    ],
)
def test_calibration_malformed(tmp_path, text, line, fragment):
    expect_error(write(tmp_path, text), read_calibration, line, fragment)


# ---------------------------------------------------------------- ezloophw

WIRES = ["limb0_fwd", "limb0_rev", "limb1_fwd", "limb1_rev"]
PLANTED = {"limb0_fwd": "MCPtemp_2", "limb0_rev": "MCPtemp_0", "limb1_fwd": "MCPtemp_3", "limb1_rev": "MCPtemp_1"}


def ezloop_text(
    n=400,
    drive=("limb0_fwd", "limb0_rev", "limb1_fwd", "limb1_rev"),
    seed=0,
    start_ms=62568092,
    params="{'duty_min': -0.8, 'ctrl_period': 200, 'temp_constraint': [115.0, 115.0], 'n_limb': 2, "
    "'trajfilepath': None, 'read_traj': False}",
):
    """A small ezloophw log: planted wire->thermocouple mapping, overlapping drives, 2-row sensor repeats."""
    rng = np.random.default_rng(seed)
    header = (
        ["Timestamp (millisec since midnight today)", "Test time"]
        + [f"pwm_duty_{w}" for w in WIRES]
        + [f"unconstrained_pwm_duty_lim{w[4:]}" for w in WIRES]
        + ["u_setpoint_limb0", "u_setpoint_limb1", "temp_limit", "Bendlabs_0", "Bendlabs_1"]
        + [f"MCPtemp_{i}" for i in range(4)]
        + ["tagid_x_101", "tagid_y_101", "tagid_x_102", "tagid_y_102"]
    )
    duty = {w: np.zeros(n) for w in WIRES}
    for k, w in enumerate(WIRES):  # each wire on alone, then pairs on together
        if w in drive:
            duty[w][20 + 40 * k : 40 + 40 * k] = 0.35
            duty[w][200 + 30 * (k % 2) : 225 + 30 * (k % 2)] = 0.3 if k < 2 else 0.0
            duty[w][300 + 20 * (k // 2) : 320 + 20 * (k // 2)] = 0.25
    temp = {f"MCPtemp_{i}": np.full(n, 30.0 + i) for i in range(4)}
    lag = 4
    for w, ch in PLANTED.items():
        t = temp[ch]
        for k in range(1, n):
            heat = duty[w][k - lag] if k >= lag else 0.0
            t[k] = t[k - 1] + 25.0 * heat - 0.03 * (t[k - 1] - 30.0)
    lines = ["ezloophw-py logger started on:,2023-4-4_172244", "ctrl_params:," + params, ",".join(header)]
    ms = start_ms
    for k in range(n):
        ms += 200 + int(rng.integers(-1, 4))
        row = [str(ms), f"{k * 0.2:.6f}"]
        row += [f"{duty[w][k]:.6f}" for w in WIRES] + [f"{duty[w][k]:.6f}" for w in WIRES]
        row += ["0.0", "0.0", "115.000000", "0.0", "0.0"]
        row += [f"{round(temp[f'MCPtemp_{i}'][k - k % 2] * 16) / 16:.2f}" for i in range(4)]  # 1/16 degC, 2-row repeat
        seen = k % 7 != 3
        row += ([f"{100 + k * 0.1:.3f}", f"{50 + k * 0.05:.3f}"] if seen else ["0.0", "0.0"]) + ["12.5", "0.0"]
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def test_ezloophw_detects_the_planted_mapping(tmp_path):
    p = write(tmp_path, ezloop_text())
    assert is_ezloophw(p)
    log = read_ezloophw(p)
    assert log.params["temp_constraint"] == [115.0, 115.0] and log.params["trajfilepath"] is None
    assert log.started_at.year == 2023 and log.started_at.hour == 17
    assert log.driven_wires() == WIRES
    series = log.wire_series()
    assert {s.wire: s.temp_column for s in series} == PLANTED
    assert all(s.mapping.source == "detected" and s.mapping.score >= 5 for s in series)
    s = series[0]
    assert s.t_s[0] == 0.0 and np.all(np.diff(s.t_s) > 0.19) and s.temp_limit_c[0] == 115.0
    x, y = s.tags[101]
    assert np.isnan(x[3]) and np.isnan(y[3]) and not np.isnan(x[4])
    x2, y2 = s.tags[102]
    assert np.all(np.isnan(y2)) and np.all(x2 == 12.5)  # 0.0 means missing, per value
    ts = s.to_timeseries()
    assert ts.cycle.max() >= 1 and np.all(np.isnan(ts.force_n)) and ts.cycle_source == "derived"


def test_ezloophw_only_driven_wires_and_override(tmp_path):
    p = write(tmp_path, ezloop_text(drive=("limb1_fwd",)))
    log = read_ezloophw(p)
    assert log.driven_wires() == ["limb1_fwd"]
    assert [(s.wire, s.temp_column) for s in log.wire_series()] == [("limb1_fwd", "MCPtemp_3")]
    forced = log.wire_series({"limb1_fwd": "1"})
    assert forced[0].temp_column == "MCPtemp_1" and forced[0].mapping.source == "override"
    assert parse_mapping("limb0_fwd=MCPtemp_1, limb1_fwd=2") == {"limb0_fwd": "MCPtemp_1", "limb1_fwd": "2"}
    with pytest.raises(WireMappingError, match="unknown thermocouple"):
        log.wire_series({"limb1_fwd": "MCPtemp_9"})
    with pytest.raises(WireMappingError, match="unknown wire"):
        log.wire_series({"limb7_fwd": "MCPtemp_1"})
    with pytest.raises(WireMappingError, match="WIRE=CHANNEL"):
        parse_mapping("limb0_fwd:1")
    cal = read_calibration(p)
    assert (cal.source, cal.wire, cal.channel) == ("ezloophw", "limb1_fwd", "MCPtemp_3")


def test_ezloophw_partial_override_detects_the_rest(tmp_path):
    log = read_ezloophw(write(tmp_path, ezloop_text()))
    got = {s.wire: (s.temp_column, s.mapping.source) for s in log.wire_series({"pwm_duty_limb0_fwd": "MCPtemp_2"})}
    assert got["limb0_fwd"] == ("MCPtemp_2", "override")
    assert {w: c for w, (c, _) in got.items()} == PLANTED
    with pytest.raises(WireMappingError, match="one thermocouple to two wires"):
        log.wire_series({"limb0_fwd": "MCPtemp_2", "limb1_fwd": "MCPtemp_2"})


def test_ezloophw_wire_without_thermocouple_asks_for_a_mapping(tmp_path):
    text = ezloop_text(drive=("limb0_fwd",))
    lines = text.splitlines()
    header = lines[2].split(",")
    col = header.index("MCPtemp_2")  # the planted channel of limb0_fwd stays cold (thermocouple off the wire)
    for i in range(3, len(lines)):
        cells = lines[i].split(",")
        cells[col] = "30.00"
        lines[i] = ",".join(cells)
    log = read_ezloophw(write(tmp_path, "\n".join(lines) + "\n"))
    with pytest.raises(WireMappingError, match="no thermocouple follows limb0_fwd.*limb0_fwd=MCPtemp_N"):
        log.wire_series()


def test_ezloophw_calibration_needs_a_wire_when_several_were_driven(tmp_path):
    p = write(tmp_path, ezloop_text())
    with pytest.raises(WireMappingError, match="drove 4 wires"):
        read_calibration(p)
    cal = read_calibration(p, wire="limb0_rev")
    assert cal.channel == "MCPtemp_0"
    with pytest.raises(WireMappingError, match="not driven"):
        read_calibration(write(tmp_path, ezloop_text(drive=("limb1_fwd",)), "g.csv"), wire="limb0_rev")


def test_ezloophw_incomplete_last_row_is_dropped_with_a_warning(tmp_path):
    text = ezloop_text()
    p = write(tmp_path, text + "62700000,80.0,0.0,0.0\n")
    log = read_ezloophw(p)
    assert log.t_s.size == 400 and "incomplete last row" in log.warnings[0]


def test_ezloophw_timestamp_past_midnight(tmp_path):
    log = read_ezloophw(write(tmp_path, ezloop_text(n=50, start_ms=86_400_000 - 3_000)))
    assert np.all(np.diff(log.t_s) > 0.19) and log.t_s[-1] == pytest.approx(10.0, abs=0.2)


def _mutate(text, line_no, new):
    lines = text.splitlines()
    lines[line_no - 1] = new(lines[line_no - 1])
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "mutation,line,fragment",
    [
        (lambda t: _mutate(t, 1, lambda s: "some other logger,2023"), 1, "not an ezloophw log"),
        (lambda t: _mutate(t, 2, lambda s: "params:,{}"), 2, "expected 'ctrl_params:,{...}'"),
        (lambda t: _mutate(t, 2, lambda s: "ctrl_params:,{'kp': [0.008, 0.008"), 2, "not a Python literal"),
        (
            lambda t: _mutate(t, 2, lambda s: "ctrl_params:,__import__('os').system('touch /tmp/pwned_smatui')"),
            2,
            "not a Python literal",
        ),
        (lambda t: _mutate(t, 2, lambda s: "ctrl_params:,[1, 2]"), 2, "ctrl_params is a list, expected a dict"),
        (lambda t: _mutate(t, 3, lambda s: s.replace("MCPtemp_", "TC_")), 3, "no MCPtemp_<n> column"),
        (
            lambda t: _mutate(t, 3, lambda s: s.replace("Timestamp (millisec since midnight today),Test time", "a,b")),
            3,
            "no time column",
        ),
        (lambda t: _mutate(t, 10, lambda s: s.rsplit(",", 3)[0]), 10, "fields, the header (line 3) has"),
        (lambda t: _mutate(t, 12, lambda s: s.replace("115.000000", "hot")), 12, "'temp_limit' is not a number"),
        (lambda t: _mutate(t, 9, lambda s: "62568092" + s[s.index(",") :]), 9, "timestamp does not increase"),
        (lambda t: _mutate(t, 30, lambda s: s.replace(",0.350000,", ",35.000000,", 1)), 30, "outside 0..1"),
        (lambda t: "\n".join(t.splitlines()[:2]) + "\n", 3, "ends before the column-name line"),
        (lambda t: "\n".join(t.splitlines()[:3]) + "\n", 4, "no data rows"),
    ],
)
def test_ezloophw_malformed(tmp_path, mutation, line, fragment):
    p = write(tmp_path, mutation(ezloop_text(n=40)))
    expect_error(p, read_ezloophw, line, fragment)
    assert not Path("/tmp/pwned_smatui").exists()  # the parameter line is never executed


def test_ezloophw_quoted_parameter_line(tmp_path):
    text = ezloop_text(n=20, params='"{\'name\': ""a,b"", \'kp\': [1, 2]}"')
    log = read_ezloophw(write(tmp_path, text))
    assert log.params == {"name": "a,b", "kp": [1, 2]}


# ---------------------------------------------------------------- the lab's own logs, when this machine has them


@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="lab sample logs not on this machine")
def test_lab_logs_driven_wire_mapping():
    expected = {
        "ezloophw_2limb_2023-4-4_172244.csv": {
            "limb0_fwd": "MCPtemp_1",
            "limb0_rev": "MCPtemp_0",
            "limb1_fwd": "MCPtemp_2",
            "limb1_rev": "MCPtemp_3",
        },
        "ezloophw_2limb_2023-4-5_103831.csv": {"limb0_fwd": "MCPtemp_1"},
    }
    for name, mapping in expected.items():
        path = SHARED_DATA / name
        if not path.exists():
            continue
        log = read_ezloophw(path)
        assert log.warnings == []
        series = log.wire_series()
        assert {s.wire: s.temp_column for s in series} == mapping, name
        for s in series:
            assert np.nanmax(s.temp_c) > 60  # the thermocouple of a driven wire got hot
            assert np.isnan(s.tags[101][0]).any()  # missed detections are NaN, not 0.0
            assert np.nanmin(s.tags[101][0]) > 0
