"""`smatui run` reports each cycle on stderr; --quiet silences it; --json on stdout is unchanged (issue 13.17)."""

import io
import json
import re

from smatui.cli import main
from smatui.cli.progress import ProgressPrinter
from smatui.control.loop import CycleSummary

RUN = ["run", "--rig", "sim", "--controller", "C2", "--t-set", "140", "--cycles", "3", "--bundle", "B01", "--seed", "1"]


def test_one_line_per_cycle_on_stderr_and_json_alone_on_stdout(tmp_path, capsys):
    rc = main([*RUN, "--sessions", str(tmp_path), "--json"])
    captured = capsys.readouterr()
    assert rc == 0
    doc = json.loads(captured.out)  # stdout is the JSON object and nothing else
    assert doc["cycles_completed"] == 3
    lines = [line for line in captured.err.splitlines() if line.startswith("cycle ")]  # warnings may come first
    assert len(lines) == 3, captured.err
    for n, line in enumerate(lines, 1):
        assert re.match(rf"cycle {n}/3  F_max \d+\.\d{{3}} N  peak \d+\.\d degC  time left \d+:\d\d", line), line
    assert "time left 0:00" in lines[-1]


def test_quiet_silences_the_progress(tmp_path, capsys):
    rc = main([*RUN, "--sessions", str(tmp_path), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0 and "completed" in captured.out
    assert not [line for line in captured.err.splitlines() if line.startswith("cycle ")], captured.err


def summary(cycle, t0, t1):
    return CycleSummary(cycle, t0, t1, 141.0, 1.25, t1 - 5, t0, t1, 300, 0.2)


def test_a_terminal_gets_a_bar_redrawn_in_place(monkeypatch):
    monkeypatch.setenv("COLUMNS", "120")  # the bar is cut to the terminal's width: not the one pytest runs in
    out = io.StringIO()
    p = ProgressPrinter(4, 100.0, stream=out, bar=True)
    p.on_cycle(summary(1, 0.0, 60.0))
    p.on_cycle(summary(2, 60.0, 120.0))
    p.on_finish()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and "\n" not in text[:-1]
    assert "[############------------] cycle 2/4" in text and "time left 2:00" in text
