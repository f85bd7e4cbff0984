import json
import signal
import subprocess
import sys
import time

import pytest

from smatui.cli import main
from smatui.store.session import read_session


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "smatui.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=120
    )


def test_run_json_contract(tmp_path, capsys):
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
            "3",
            "--bundle",
            "B01",
            "--sessions",
            str(tmp_path),
            "--seed",
            "4",
            "--json",
        ]
    )
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("session", "status", "controller", "t_set_c", "cycles_completed", "samples", "max_temp_c", "cycles"):
        assert key in doc
    assert doc["status"] == "completed" and doc["controller"] == "C2" and doc["t_set_c"] == 140.0
    assert doc["cycles_completed"] == 3 and len(doc["cycles"]) == 3
    assert set(doc["cycles"][0]) >= {"cycle", "f_max_n"} and doc["cycles"][0]["cycle"] == 1
    assert doc["max_temp_c"] <= 143
    s = read_session(doc["session"])
    assert len(s.samples) == doc["samples"]
    assert s.meta("seed") == 4 and s.meta("supervisor")["gamma"] == 0.15
    assert s.meta("model_source") == "nominal:sim"
    assert s.meta("bundle_id") == "B01" and s.meta("rig")["backend"] == "sim"


def test_same_seed_same_result(tmp_path, capsys):
    docs = []
    for name in ("a", "b"):  # separate registries: the same fresh bundle twice
        main(
            [
                "run",
                "--controller",
                "C1",
                "--t-set",
                "150",
                "--cycles",
                "2",
                "--bundle",
                "B02",
                "--sessions",
                str(tmp_path / name),
                "--seed",
                "9",
                "--json",
            ]
        )
        docs.append(json.loads(capsys.readouterr().out))
    assert docs[0]["cycles"] == docs[1]["cycles"] and docs[0]["samples"] == docs[1]["samples"]


def test_a_simulated_bundle_keeps_its_fatigue_across_sessions(tmp_path, capsys):
    argv = [
        "run",
        "--controller",
        "C2",
        "--t-set",
        "200",
        "--cycles",
        "15",
        "--bundle",
        "B03",
        "--sessions",
        str(tmp_path),
        "--json",
    ]
    main(argv + ["--session", "one"])
    first = json.loads(capsys.readouterr().out)["cycles"]
    main(argv + ["--session", "two"])
    second = json.loads(capsys.readouterr().out)["cycles"]
    assert second[0]["f_max_n"] < first[0]["f_max_n"] - 0.2  # no fresh force after the first 15 cycles


@pytest.mark.parametrize(
    "args,message",
    [
        (["--controller", "C2", "--t-set", "300"], "hard limit"),
        (["--controller", "C2", "--t-set", "140", "--cycles", "0"], "positive"),
        (["--controller", "C2", "--t-set", "140", "--cycles", "-3"], "positive"),
        (["--controller", "C9", "--t-set", "140"], "unknown controller"),
        (["--controller", "C2", "--t-set", "140", "--bundle", "../evil"], "plain name"),
        (["--controller", "C2", "--t-set", "abc"], "must be a number"),
        (["--controller", "C2", "--t-set", "140", "--speed", "-1"], "positive"),
        (["--controller", "C2", "--t-set", "140", "--channel", "9"], "channel 9"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, message):
    argv = ["run", "--sessions", str(tmp_path / "s"), *args]
    if "--bundle" not in args:
        argv += ["--bundle", "B01"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and message in err and "error" in err
    assert not (tmp_path / "s").exists() or not list((tmp_path / "s").glob("*.h5"))


def test_existing_session_is_refused(tmp_path, capsys):
    argv = [
        "run",
        "--controller",
        "C2",
        "--t-set",
        "140",
        "--cycles",
        "1",
        "--bundle",
        "B01",
        "--sessions",
        str(tmp_path),
        "--session",
        "same",
    ]
    assert main(argv) == 0
    before = (tmp_path / "same.h5").read_bytes()
    capsys.readouterr()
    assert main(argv) == 2
    assert "already exists" in capsys.readouterr().err
    assert (tmp_path / "same.h5").read_bytes() == before


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_the_run_with_heaters_off(tmp_path, sig):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "smatui.cli",
            "run",
            "--controller",
            "C2",
            "--t-set",
            "140",
            "--cycles",
            "5",
            "--bundle",
            "B01",
            "--sessions",
            str(tmp_path),
            "--session",
            "sig",
            "--speed",
            "10",
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    path = tmp_path / "sig.h5"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # wait until it is heating and has flushed some samples
        if path.exists():
            try:
                if len(read_session(path).samples) > 10:
                    break
            except Exception:
                pass
        time.sleep(0.1)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, err
    doc = json.loads(out)
    assert doc["status"] == "aborted" and signal.Signals(sig).name in doc["reason"]
    s = read_session(path)
    assert s.status == "aborted"
    off = [e for e in s.events if e["kind"] == "heaters_off"]
    assert off and "[0.0, 0.0, 0.0, 0.0]" in off[0]["message"]
    assert s.samples["u"][:10].max() > 0  # it really was heating


def test_calibrate_on_the_simulated_rig_prints_the_contract(tmp_path, capsys):
    rc = main(["calibrate", "--rig", "sim", "--minutes", "3", "--sessions", str(tmp_path), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in (
        "t_amb_c",
        "alpha1",
        "alpha2",
        "dt_s",
        "a1",
        "a2",
        "a3",
        "one_step_rmse_c",
        "free_run_rmse_c",
        "samples",
    ):
        assert key in doc
    assert doc["samples"] == 901 and doc["dt_s"] == 0.2
    assert doc["alpha1"] < 0 < doc["alpha2"]


def test_calibrated_model_file_feeds_the_run(tmp_path, capsys):
    model = tmp_path / "m.json"
    assert main(["calibrate", "--minutes", "3", "--sessions", str(tmp_path), "--save-model", str(model)]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "run",
                "--controller",
                "C2",
                "--t-set",
                "130",
                "--cycles",
                "1",
                "--bundle",
                "B01",
                "--sessions",
                str(tmp_path),
                "--model",
                str(model),
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert read_session(doc["session"]).meta("model_source") == f"file:{model}"


def test_lift_protocol_run_tracks_and_reports_peaks(tmp_path, capsys):
    rc = main(
        [
            "run",
            "--protocol",
            "lift",
            "--bundle",
            "L1",
            "--cycles",
            "1",
            "--t-set",
            "140",
            "--controller",
            "C1",
            "--sessions",
            str(tmp_path),
            "--json",
        ]
    )
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert rc == 0 and doc["protocol"] == "lift" and doc["status"] == "completed"
    assert "no fatigue history" in captured.err
    assert doc["tracking"]["frames"] > 50 and doc["tracking"]["detected"] == doc["tracking"]["frames"]
    assert doc["peaks"][0]["cycle"] == 1 and doc["peaks"][0]["peak_mm"] > 10
    assert len(read_session(doc["session"]).series["lift"]) == doc["tracking"]["frames"]


def test_lift_run_survives_a_registry_that_cannot_be_updated(tmp_path, capsys, monkeypatch):
    """cmd_run_lift used to let record_session's error escape after the run (cmd_run guarded it)."""
    from smatui.store.bundles import BundleRegistry
    from smatui.store.session import SessionError

    def broken(*a, **k):
        raise SessionError("bundle registry is read-only")

    monkeypatch.setattr(BundleRegistry, "record_session", broken)
    rc = main(
        [
            "run",
            "--protocol",
            "lift",
            "--bundle",
            "L2",
            "--cycles",
            "1",
            "--t-set",
            "140",
            "--controller",
            "C1",
            "--sessions",
            str(tmp_path),
            "--json",
        ]
    )
    captured = capsys.readouterr()
    assert rc == 0 and json.loads(captured.out)["status"] == "completed"
    assert "smatui: warning: bundle registry not updated: bundle registry is read-only" in captured.err


def test_calibrate_stores_a_plausible_fit_with_its_channel(tmp_path, capsys):
    """Only the TUI used to check plausibility and keep the channel; the CLI now accepts through the bench."""
    from smatui.store.bundles import BundleRecord, BundleRegistry

    BundleRegistry(tmp_path).register(BundleRecord(id="C01"))
    assert main(["calibrate", "--minutes", "3", "--sessions", str(tmp_path), "--bundle", "C01", "--channel", "1"]) == 0
    rec = BundleRegistry(tmp_path).get("C01")
    assert rec.state == "calibrated" and rec.model["channel"] == 1 and "accepted_at" in rec.model


def test_an_unreadable_registry_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "bundles.json").write_text("{not json")
    rc = main(
        ["run", "--controller", "C2", "--t-set", "140", "--cycles", "1", "--bundle", "B09", "--sessions", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("smatui: error: bundle registry") and len(err.strip().splitlines()) == 1


def test_a_bundle_that_ran_before_is_said_as_the_tui_says_it(tmp_path, capsys):
    """The run service's one wording: the TUI's bundle line asks about it, the CLI says it on stderr."""
    argv = [
        "run",
        "--controller",
        "C2",
        "--t-set",
        "120",
        "--cycles",
        "1",
        "--bundle",
        "R1",
        "--sessions",
        str(tmp_path),
    ]
    assert main([*argv, "--quiet", "--session", "first"]) == 0
    assert "already run" not in capsys.readouterr().err
    assert main([*argv, "--quiet", "--session", "second"]) == 0
    err = capsys.readouterr().err
    assert "smatui: warning: bundle R1 has already run 1 cycles" in err and "fresh bundle per trial" in err
