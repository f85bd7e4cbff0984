"""`smatui run --resume SESSION_FILE` after a SIGKILLed `smatui run`, and `--stop-when-settled`."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from smatui.cli import main
from smatui.store.bundles import BundleRegistry
from smatui.store.session import read_session

# `smatui run` as a lab would start it, killed (SIGKILL) in cycle 4 once cycles 1-3 are on disk.
KILLED = Path(__file__).resolve().parents[1] / "support" / "killed_in_cycle_4.py"
RUN = ["--controller", "C2", "--t-set", "140", "--bundle", "B5", "--cycles", "6", "--session", "first"]


def killed_run(folder, *extra):
    argv = [sys.executable, str(KILLED), "run", str(folder), *RUN, *extra]
    return subprocess.run(argv, capture_output=True, text=True, timeout=120)


def test_a_killed_run_resumes_at_its_next_cycle(tmp_path, capsys):
    first = tmp_path / "first.h5"
    out = killed_run(tmp_path)
    assert out.returncode == -signal.SIGKILL, out.stderr
    dead = read_session(first)
    assert dead.status == "running"
    done_before = len(dead.cycles)
    assert done_before == 3

    assert main(["run", "--resume", str(first), "--sessions", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["resumed_from"] == str(first) and doc["cycle_offset"] == done_before
    assert doc["trial_cycles_completed"] == 6 and doc["cycles_completed"] == 6 - done_before
    second = read_session(doc["session"])
    assert second.path.name == "first_r1.h5"
    assert second.meta("resumed_from") == str(first) and second.meta("controller") == "C2"
    assert [e["kind"] for e in second.events][:2] == ["resumed", "start"]
    assert BundleRegistry(tmp_path).get("B5").cycles_done == 6  # each cycle counted once
    assert main(["report", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["trials"]) == 1


def test_a_resumed_run_keeps_the_end_of_test_rule_it_ran_with(tmp_path, capsys):
    """Started with --stop-when-settled, killed, resumed without the flag: the rule goes on (the dead piece's
    ``stop_rule`` attribute), so a technician cannot lose it by forgetting to repeat a flag."""
    first = tmp_path / "first.h5"
    out = killed_run(tmp_path, "--stop-when-settled")
    assert out.returncode == -signal.SIGKILL, out.stderr
    rule = read_session(first).meta("stop_rule")
    assert rule and rule["min_cycles"] == 50
    assert main(["run", "--resume", str(first), "--sessions", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert read_session(doc["session"]).meta("stop_rule") == rule


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["run", "--t-set", "140", "--bundle", "B1"], "--controller"),
        (["run", "--resume", "nope.h5"], "no session file"),
    ],
)
def test_bad_run_arguments_are_one_line_errors(tmp_path, capsys, argv, msg):
    assert main(argv + ["--sessions", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


def test_resume_refuses_parameters_and_finished_trials(tmp_path, capsys):
    assert (
        main(
            [
                "run",
                "--controller",
                "C2",
                "--t-set",
                "140",
                "--bundle",
                "B1",
                "--cycles",
                "1",
                "--sessions",
                str(tmp_path),
                "--session",
                "done",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["run", "--resume", str(tmp_path / "done.h5"), "--t-set", "150", "--sessions", str(tmp_path)]) == 2
    assert "drop --t-set" in capsys.readouterr().err
    assert main(["run", "--resume", str(tmp_path / "done.h5"), "--sessions", str(tmp_path)]) == 2
    assert "completed its trial" in capsys.readouterr().err


def test_stop_when_settled_ends_a_run_early(tmp_path, capsys):
    assert (
        main(
            [
                "run",
                "--controller",
                "C2",
                "--t-set",
                "190",
                "--bundle",
                "C2-190",
                "--seed",
                "1",
                "--stop-when-settled",
                "--sessions",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["stopped_early"] is True and doc["status"] == "completed" and 50 <= doc["cycles_completed"] < 100
