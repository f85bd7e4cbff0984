"""`smatui import` writes sessions the report can read; malformed files get one line and exit 2."""

import json
from pathlib import Path

import numpy as np
import pytest

from smatui.cli import main
from smatui.store.session import read_session

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def write_timeseries(path: Path, cycles=12, with_cycle=False):
    """A C2-like series: 45 s heat / 65 s cool at 0.2 s, with force that fatigues."""
    rows = ["t_s,temp_c,force_n,duty" + (",cycle" if with_cycle else "")]
    t = 0.0
    for v in range(1, cycles + 1):
        f_peak = 1.5 + 0.7 * np.exp(-v / 5)
        for k in range(550):
            heating = k < 225
            temp = 140 - 100 * np.exp(-k / 20) if heating else 35 + 100 * np.exp(-(k - 225) / 60)
            force = f_peak * min(1.0, k / 50) if heating else f_peak * np.exp(-(k - 225) / 10)
            row = f"{t:.1f},{temp:.3f},{force:.4f},{0.5 if heating else 0.0}"
            rows.append(row + (f",{v}" if with_cycle else ""))
            t += 0.2
    path.write_text("\n".join(rows) + "\n")


def test_import_timeseries_then_report(tmp_path, capsys):
    csv = tmp_path / "ts.csv"
    write_timeseries(csv)
    rc = main(
        [
            "import",
            "timeseries",
            str(csv),
            "--controller",
            "C2",
            "--t-set",
            "140",
            "--bundle",
            "B07",
            "--sessions",
            str(tmp_path / "s"),
            "--session",
            "imp",
        ]
    )
    assert rc == 0
    s = read_session(tmp_path / "s" / "imp.h5")
    assert (
        s.meta("controller") == "C2" and s.meta("bundle_id") == "B07" and s.meta("source")["format"] == "timeseries-csv"
    )
    assert len(s.samples) == 12 * 550 and s.samples["cycle"].max() == 12
    capsys.readouterr()
    assert main(["report", str(tmp_path / "s"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (trial,) = doc["trials"]
    assert trial["cycles"] == 12 and trial["bundle"] == "B07"
    assert trial["fit"]["f_inf_n"] == pytest.approx(1.5, abs=0.1)


@pytest.mark.parametrize(
    "content,needle",
    [
        ("t_s,temp_c,force_n\n0,30,0\n", "duty"),
        ("t_s,temp_c,force_n,duty\n0,30,0,0.5\n0.2,31,x,0.5\n", "line 3"),
        ("t_s,temp_c,force_n,duty\n0,30,0,0.5\n0.2,31,0,50\n", "line 3"),
        ("", "empty"),
    ],
)
def test_malformed_timeseries_is_one_line_exit_2(tmp_path, capsys, content, needle):
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    rc = main(
        [
            "import",
            "timeseries",
            str(csv),
            "--controller",
            "C2",
            "--t-set",
            "140",
            "--bundle",
            "B07",
            "--sessions",
            str(tmp_path / "s"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err
    assert not (tmp_path / "s").exists() or not list((tmp_path / "s").glob("*.h5"))


def write_ezloophw(path: Path, n=900, driven_channel=2):
    """A small ezloophw log: limb0_fwd heats MCPtemp_<driven_channel>; tag 101 seen only sometimes."""
    cols = [
        "Timestamp (millisec since midnight today)",
        "Test time",
        "pwm_duty_limb0_fwd",
        "pwm_duty_limb0_rev",
        "unconstrained_pwm_duty_lim0_fwd",
        "unconstrained_pwm_duty_lim0_rev",
        "u_setpoint_limb0",
        "temp_limit",
        "MCPtemp_0",
        "MCPtemp_1",
        "MCPtemp_2",
        "MCPtemp_3",
        "tagid_x_101",
        "tagid_y_101",
    ]
    lines = [
        "ezloophw-py logger started on:,2023-4-4_172244",
        "ctrl_params:,{'duty_min': -0.8, 'duty_max': 0.8, 'ctrl_period': 200, 'supervisor_gamma': [0.2], 'n_limb': 1}",
        ",".join(cols),
    ]
    rng = np.random.default_rng(0)
    temp = 30.0
    for k in range(n):
        duty = 0.35 if (k // 75) % 2 == 1 else 0.0
        temps = [30.0 + rng.normal(0, 0.1) for _ in range(4)]
        temps[driven_channel] = temp
        seen = k % 3 != 0
        row = [
            62568092 + 200 * k,
            k * 0.2,
            duty,
            0.0,
            duty,
            0.0,
            duty,
            115.0,
            *[round(x * 16) / 16 for x in temps],
            300.0 + k * 0.1 if seen else 0.0,
            200.0 if seen else 0.0,
        ]
        lines.append(",".join(str(x) for x in row))
        temp += (-0.079 * (temp - 30.0) + 29.22 * duty) * 0.2
    path.write_text("\n".join(lines) + "\n")


def test_import_ezloophw_finds_the_driven_thermocouple_and_keeps_missed_tags_as_nan(tmp_path, capsys):
    log = tmp_path / "ezloophw_test.csv"
    write_ezloophw(log, driven_channel=2)
    assert main(["import", "ezloophw", str(log), "--sessions", str(tmp_path / "s"), "--bundle", "EZ"]) == 0
    out = capsys.readouterr().out
    assert "MCPtemp_2" in out
    s = read_session(tmp_path / "s" / "EZ_limb0_fwd.h5")
    assert s.meta("source")["temp_column"] == "MCPtemp_2" and s.meta("ctrl_params")["n_limb"] == 1
    tags = s.series["tags"]
    assert np.isnan(tags["x_px"][::3]).all() and np.isfinite(tags["x_px"][1::3]).all()
    assert s.samples["temp_c"][:, 0].max() > 80


def test_import_ezloophw_mapping_override(tmp_path, capsys):
    log = tmp_path / "ezloophw_test.csv"
    write_ezloophw(log, driven_channel=2)
    assert (
        main(["import", "ezloophw", str(log), "--sessions", str(tmp_path / "s"), "--map", "limb0_fwd=MCPtemp_3"]) == 0
    )
    assert "MCPtemp_3 (given)" in capsys.readouterr().out


def test_calibrate_from_either_csv_format(tmp_path, capsys):
    log = tmp_path / "ezloophw_test.csv"
    write_ezloophw(log)
    assert main(["calibrate", "--from-csv", str(log), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["alpha2"] == pytest.approx(29.22, rel=0.1) and doc["samples"] == 900
    plain = tmp_path / "cal.csv"
    rows = ["t_s,temp_c,duty"]
    temp = 30.0
    for k in range(600):
        duty = 0.3 if (k // 50) % 2 else 0.05
        rows.append(f"{k * 0.2:.1f},{temp:.3f},{duty}")
        temp += (-0.08 * (temp - 28.0) + 30.0 * duty) * 0.2
    plain.write_text("\n".join(rows) + "\n")
    assert main(["calibrate", "--from-csv", str(plain), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["t_amb_c"] == pytest.approx(28.0, abs=0.1) and doc["alpha1"] == pytest.approx(-0.08, rel=0.01)
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,temp_c\n0,1\n")
    assert main(["calibrate", "--from-csv", str(bad)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="the lab's logs are not on this machine")
def test_the_labs_own_logs_import(tmp_path, capsys):
    for log in sorted(SHARED_DATA.glob("ezloophw_*.csv")):
        assert main(["import", "ezloophw", str(log), "--sessions", str(tmp_path / log.stem)]) == 0
        assert list((tmp_path / log.stem).glob("*.h5"))
