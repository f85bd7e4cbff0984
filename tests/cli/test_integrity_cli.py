"""Issue 11, points 4, 6 and 8 on the command line: each attack is one line on stderr, the right exit
status, no traceback, and (before any heating) no session file."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from smatui.cli import EXIT_RUN_FAILED, main

RUN = ["run", "--controller", "C2", "--t-set", "140", "--cycles", "1", "--bundle", "B01"]


def _percycle(tmp: Path, rows: list[str]) -> str:
    path = tmp / "per.csv"
    path.write_text("controller,t_set_c,cycle,f_max_n\n" + "\n".join(rows) + "\n")
    return str(path)


def _model(tmp: Path, doc) -> str:
    path = tmp / "model.json"
    path.write_text(json.dumps(doc))
    return str(path)


def _corrupt_registry(tmp: Path) -> str:
    folder = tmp / "s"
    folder.mkdir(exist_ok=True)
    (folder / "bundles.json").write_text("{half a registry")
    return str(folder)


def _a_file(tmp: Path) -> str:
    (tmp / "plainfile").write_text("x")
    return str(tmp / "plainfile")


# (argv builder, expected exit, words in the one line). The builders get tmp_path; '{s}' is the sessions folder.
CASES = {
    # point 4: values that switch protection off or poison the result
    "hard-limit nan": (lambda t: [*RUN, "--hard-limit", "nan"], 2, "finite"),
    "hard-limit inf": (lambda t: [*RUN, "--hard-limit", "inf"], 2, "finite"),
    "hard-limit 1000": (lambda t: [*RUN, "--hard-limit", "1000"], 2, "out of range"),
    "t-set nan": (lambda t: ["run", "--controller", "C1", "--t-set", "nan", "--bundle", "B1"], 2, "finite"),
    "calibrate temp-limit nan": (lambda t: ["calibrate", "--temp-limit", "nan"], 2, "finite"),
    "calibrate temp-limit 400": (lambda t: ["calibrate", "--temp-limit", "400"], 2, "out of range"),
    "calibrate minutes inf": (lambda t: ["calibrate", "--minutes", "inf"], 2, "finite"),
    "import t-set -300": (
        lambda t: ["import", "timeseries", "x.csv", "--controller", "C1", "--t-set", "-300", "--bundle", "B1"],
        2,
        "out of range",
    ),
    "import t-set nan": (
        lambda t: ["import", "timeseries", "x.csv", "--controller", "C1", "--t-set", "nan", "--bundle", "B1"],
        2,
        "finite",
    ),
    "import t-set inf": (
        lambda t: ["import", "timeseries", "x.csv", "--controller", "C1", "--t-set", "inf", "--bundle", "B1"],
        2,
        "finite",
    ),
    "report csv controller C9": (lambda t: ["report", "--csv", _percycle(t, ["C9,140,1,1.5"])], 2, "neither C1 nor C2"),
    "report csv t_set -500": (lambda t: ["report", "--csv", _percycle(t, ["C1,-500,1,1.5"])], 2, "out of range"),
    "seed negative": (lambda t: [*RUN, "--seed", "-1"], 2, "out of range"),
    "gamma nan": (lambda t: [*RUN, "--gamma", "nan"], 2, "finite"),
    # point 6: tracebacks that become one line
    "sessions is a file": (lambda t: [*RUN, "--sessions", _a_file(t)], 2, "is a file"),
    "calibrate channel 9": (lambda t: ["calibrate", "--minutes", "1", "--channel", "9"], 2, "channel 9"),
    "save-model into a missing folder": (
        lambda t: ["calibrate", "--minutes", "1", "--save-model", str(t / "nope" / "m.json")],
        2,
        "does not exist",
    ),
    "model is a JSON list": (lambda t: [*RUN, "--model", _model(t, [1, 2, 3])], 2, "JSON object"),
    "model dt_s null": (
        lambda t: [*RUN, "--model", _model(t, {"a1": 0.98, "a2": 5.0, "a3": 0.7, "dt_s": None})],
        2,
        "dt_s",
    ),
    "corrupt bundles.json": (lambda t: [*RUN, "--sessions", _corrupt_registry(t)], 2, "reindex"),
    "csv cycle 1e20": (lambda t: ["report", "--csv", _percycle(t, ["C1,140,1e20,1.5"])], 2, "out of range"),
    "speed 1e-300": (lambda t: [*RUN, "--speed", "1e-300"], 2, "out of range"),
    "camera-calib board 99999x99999": (
        lambda t: ["camera-calib", "x.png", "--board", "99999x99999", "--square-mm", "20", "--out", str(t / "c.json")],
        2,
        "out of range",
    ),
    "track quad-decimate 400": (
        lambda t: ["track", "x.avi", "--tag-size-mm", "20", "--quad-decimate", "400"],
        2,
        "out of range",
    ),
    "track quad-decimate nan": (
        lambda t: ["track", "x.avi", "--tag-size-mm", "20", "--quad-decimate", "nan"],
        2,
        "finite",
    ),
    # point 8: names and limits
    "bundle with a trailing newline": (
        lambda t: ["run", "--controller", "C2", "--t-set", "140", "--bundle", "s1\n"],
        2,
        "plain name",
    ),
    "session with a trailing newline": (lambda t: [*RUN, "--session", "s1\n"], 2, "plain name"),
    "bundle id of 65 characters": (
        lambda t: ["run", "--controller", "C2", "--t-set", "140", "--bundle", "B" * 65],
        2,
        "at most 64",
    ),
    "demo jobs 0": (lambda t: ["demo", "--jobs", "0"], 2, "out of range"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_attack_is_one_line_and_the_right_exit(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    build, code, words = CASES[case]
    argv = build(tmp_path)
    if "--sessions" not in argv and argv[0] in ("run", "calibrate"):
        argv += ["--sessions", str(tmp_path / "s")]
    rc = main(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == code, err
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in err, err
    assert not list(tmp_path.rglob("*.h5")), "a refused run left a session file"


def test_the_loser_of_two_runs_with_one_session_name_gets_one_line(tmp_path, capsys, monkeypatch):
    import smatui.procedures.fatigue as fatigue

    taken = tmp_path / "s" / "same.h5"
    taken.parent.mkdir()
    resolve = fatigue.resolve_session_path

    def race(sessions, name, spec):  # the other run creates the file right after our check
        path = resolve(sessions, name, spec)
        taken.write_bytes(b"the winner's session")
        return path

    monkeypatch.setattr(fatigue, "resolve_session_path", race)
    rc = main([*RUN, "--sessions", str(tmp_path / "s"), "--session", "same"])
    err = capsys.readouterr().err
    assert rc == 2 and "already exists" in err and len(_said(err)) == 1
    assert taken.read_bytes() == b"the winner's session"


def test_a_run_the_disk_cannot_hold_is_refused_with_the_figures(tmp_path, capsys, monkeypatch):
    import shutil

    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda p: real(p)._replace(free=300_000))
    rc = main([*RUN, "--cycles", "100", "--sessions", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert rc == 2 and "0.3 MB free" in err and "needs about" in err
    assert not list((tmp_path / "s").glob("*.h5"))


def test_a_long_bundle_id_gets_a_shortened_default_session_name(tmp_path, capsys):
    bundle = "B" + "x" * 59
    rc = main(
        [
            "run",
            "--controller",
            "C2",
            "--t-set",
            "140",
            "--cycles",
            "1",
            "--bundle",
            bundle,
            "--sessions",
            str(tmp_path),
            "--json",
        ]
    )
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    name = Path(doc["session"]).stem
    assert len(name) <= 64 and name.startswith("Bxxx") and "_fatigue_C2_140C_" in name


def test_a_second_run_on_a_bundle_in_use_is_refused(tmp_path, capsys):
    from smatui.store.bundles import BundleRegistry

    with BundleRegistry(tmp_path).bundle_in_use("B01"):
        rc = main([*RUN, "--sessions", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "in use by another run" in err


def test_demo_jobs_are_capped_at_the_core_count(tmp_path, capsys, monkeypatch):
    import concurrent.futures

    seen = {}

    class Pool(concurrent.futures.ThreadPoolExecutor):  # threads: quick, and we only count workers
        def __init__(self, max_workers):
            seen["workers"] = max_workers
            super().__init__(max_workers=max_workers)

    import smatui.procedures.demo as demo

    monkeypatch.setattr(demo, "ProcessPoolExecutor", Pool)
    rc = main(["demo", "--sessions", str(tmp_path / "d"), "--cycles", "1", "--lift-cycles", "0", "--jobs", "100000"])
    assert rc == 0
    assert seen["workers"] == (os.cpu_count() or 1)
    assert "capped" in capsys.readouterr().err


@pytest.fixture
def read_only_dir(tmp_path):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a read-only tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_sessions_on_a_read_only_filesystem_is_one_line(read_only_dir, capsys):
    rc = main([*RUN, "--sessions", str(read_only_dir / "s")])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot" in err and len(err.strip().splitlines()) == 1


def test_ctrl_c_before_the_run_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    import smatui.cli as cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert main([*RUN, "--sessions", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err


# Delays from inside main()'s imports to the first seconds of the run. (Python's own start-up, before
# any smatui code runs, takes the first ~0.1 s on a loaded 2-core machine and is left out.)
@pytest.mark.parametrize("delay_s", [0.3, 0.5, 0.8, 1.5])
def test_sigint_early_is_one_line_exit_1_and_no_running_file(tmp_path, delay_s):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "smatui.cli",
            *RUN[:-4],
            "--cycles",
            "3",
            "--bundle",
            "B01",
            "--sessions",
            str(tmp_path),
            "--speed",
            "50",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "Traceback" not in err, err
    assert proc.returncode == 1, (out, err)
    from smatui.store.session import read_session

    for path in tmp_path.glob("*.h5"):
        assert read_session(path).status in ("aborted", "fault")


def test_python_dash_m_reports_subcommand_errors_as_one_line(tmp_path):
    # As __main__, cli.py's own UsageError differed from the one the subcommands raise: traceback, exit 1.
    csv = tmp_path / "per.csv"
    csv.write_text("controller,t_set_c,cycle,f_max_n\nC9,140,1,1.5\n")
    r = subprocess.run(
        [sys.executable, "-m", "smatui.cli", "report", "--csv", str(csv)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _said(err: str) -> list[str]:
    """stderr minus what is said before heating (the summary, the interlock's warning in simulation)."""
    return [
        line
        for line in err.strip().splitlines()
        if not line.startswith(("smatui: heating:", "smatui: warning: bundle"))
    ]


def test_sigint_while_the_command_line_package_loads_is_one_line_exit_1(tmp_path):
    # Ctrl+C a moment after typing the command lands in smatui.cli's own imports (about 0.15 s of them, more
    # on a loaded machine), before main() can catch anything. The child stops itself with SIGINT from inside
    # the first subcommand module's import, so the interrupt arrives there every time.
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(
        "import importlib.abc, os, signal, sys\n"
        "class Interrupt(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'smatui.cli.calibrate':\n"
        "            sys.meta_path.remove(self)\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Interrupt())\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])])}
    as_module = [sys.executable, "-m", "smatui.cli"]
    as_console_script = [sys.executable, "-c", "from smatui.cli import console_main"]  # what the wrapper imports
    for command in (as_module, as_console_script):
        r = subprocess.run(
            [*command, *RUN, "--sessions", str(tmp_path / "s")], capture_output=True, text=True, timeout=60, env=env
        )
        assert "Traceback" not in r.stderr, r.stderr
        assert r.returncode == 1, (r.returncode, r.stderr)
        assert r.stderr.strip().splitlines() == ["smatui: interrupted (Ctrl+C): heaters off, nothing more was run"]
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())
    assert EXIT_RUN_FAILED == 1  # the status the import guard writes as a literal
