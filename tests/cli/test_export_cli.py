"""`smatui export SESSION... --csv DIR` and the columns() helper for pandas (issue 13.18)."""

import csv
import json

import numpy as np
import pytest

from smatui.cli import main
from smatui.store.session import read_session
from smatui.store.tables import columns


@pytest.fixture
def session(tmp_path, capsys):
    rc = main(
        [
            "run",
            "--rig",
            "sim",
            "--controller",
            "C2",
            "--t-set",
            "140",
            "--cycles",
            "2",
            "--bundle",
            "B01",
            "--sessions",
            str(tmp_path / "sessions"),
            "--quiet",
            "--json",
        ]
    )
    assert rc == 0
    return json.loads(capsys.readouterr().out)["session"]


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_export_writes_samples_cycles_and_events_with_units_in_the_header(tmp_path, session, capsys):
    out = tmp_path / "csv"
    name = read_session(session).path.stem
    rc = main(["export", name, "--sessions", str(tmp_path / "sessions"), "--csv", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert str(out.resolve()) in printed and "samples" in printed
    samples = read_csv(out / f"{name}_samples.csv")
    assert samples[0][:6] == ["t_s", "temp_c_ch0", "temp_c_ch1", "temp_c_ch2", "temp_c_ch3", "force_n"]
    assert "u" in samples[0] and "channel_status_ch3" in samples[0]
    s = read_session(session)
    assert len(samples) - 1 == len(s.samples)
    assert float(samples[10][1]) == pytest.approx(float(s.samples["temp_c"][9, 0]))
    cycles = read_csv(out / f"{name}_cycles.csv")
    assert cycles[0][:5] == ["cycle", "t_start_s", "t_end_s", "max_temp_c", "f_max_n"] and len(cycles) == 3
    events = read_csv(out / f"{name}_events.csv")
    assert events[0] == ["t_s", "kind", "message"] and events[-1][1] == "end"


def test_a_missing_session_is_one_line_exit_2_and_writes_nothing(tmp_path, session, capsys):
    out = tmp_path / "csv"
    rc = main(["export", session, "nope", "--csv", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "no session 'nope'" in err
    assert not out.exists()


def test_columns_flatten_every_channel_for_a_data_frame(session):
    cols = columns(session, "samples")
    n = len(read_session(session).samples)
    assert all(len(v) == n for v in cols.values())
    assert {"temp_c_ch0", "temp_c_ch3", "force_n", "u"} <= set(cols) and "temp_c" not in cols
    assert np.isfinite(cols["temp_c_ch0"]).all()


def test_the_readme_one_liner_loads_into_pandas(session):
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame(columns(session, "samples"))
    assert len(df) == len(read_session(session).samples) and "temp_c_ch0" in df.columns
