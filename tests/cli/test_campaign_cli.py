"""`smatui campaign new|status|run`: options, JSON fields of the issue, one-line errors with exit 2."""

import json

from smatui.cli import main


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_new_status_run_json(tmp_path, capsys):
    d = str(tmp_path)
    assert (
        main(
            [
                "campaign",
                "new",
                "c",
                "--grid",
                "120,150",
                "--controllers",
                "C2",
                "--cycles",
                "3",
                "--seed",
                "4",
                "--sessions",
                d,
                "--json",
            ]
        )
        == 0
    )
    plan = _json(capsys)
    assert plan["seed"] == 4 and [t["t_set_c"] for t in plan["trial"]] == [120.0, 150.0]
    assert main(["campaign", "status", "c", "--sessions", d, "--json"]) == 0
    st = _json(capsys)
    assert st["next"]["index"] == 1 and st["done"] == [] and st["rig_s_left"] > 0
    assert main(["campaign", "run", "c", "--sessions", d, "--json", "--speed", "max"]) == 0
    doc = _json(capsys)
    assert set(doc) >= {"campaign", "trials", "rig_hours", "recommended_c", "recommended_ci_c", "plant_recommended_c"}
    assert doc["campaign"] == "c" and len(doc["trials"]) == 2
    for t in doc["trials"]:
        assert {"session", "controller", "t_set_c", "cycles_completed", "stopped_early", "rig_s"} <= set(t)
        assert t["cycles_completed"] == 3 and t["stopped_early"] is False
    assert main(["campaign", "status", "c", "--sessions", d]) == 0
    assert "2 of 2 trials done" in capsys.readouterr().out


def test_paper_grid_text(tmp_path, capsys):
    assert main(["campaign", "new", "p", "--sessions", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "14 trials" in out and "fit bundle p-01-C1-100" in out


def test_errors_are_one_line_with_exit_2(tmp_path, capsys):
    d = str(tmp_path)
    assert main(["campaign", "status", "missing", "--sessions", d]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "smatui campaign new missing" in err
    assert main(["campaign", "new", "x", "--controllers", "C9", "--sessions", d]) == 2
    assert "unknown controller" in capsys.readouterr().err
    assert main(["campaign", "run", "x", "--rig", "serial", "--speed", "5", "--sessions", d]) == 2
    assert "--speed only applies" in capsys.readouterr().err


def test_a_real_rig_campaign_trial_needs_passed_checks_or_an_override(tmp_path, monkeypatch, capsys):
    """As `smatui run`: on the serial rig a trial heats only a bundle whose hot-swap checks passed, else it is
    refused before the port is opened, unless overridden (who and why go into the session)."""
    from smatui.core.clock import VirtualClock
    from smatui.procedures import campaign as cp
    from smatui.rig.sim import SimulatedRig
    from smatui.store.session import read_session

    d = str(tmp_path)
    assert (
        main(["campaign", "new", "swap", "--grid", "120", "--controllers", "C2", "--cycles", "2", "--sessions", d]) == 0
    )
    capsys.readouterr()
    assert main(["campaign", "run", "swap", "--rig", "serial", "--sessions", d]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a campaign trial on the real rig is refused" in err and "--override" in err
    assert not list(tmp_path.rglob("*.h5"))
    real_run_job = cp.run_job  # no board here: a simulated rig stands in for it; the trial's rig kind stays serial

    def on_a_stand_in(job, **kw):
        clock = VirtualClock()
        rig = SimulatedRig(clock)
        try:
            return real_run_job(job, rig=rig, clock=clock, **kw)
        finally:
            rig.close()

    monkeypatch.setattr(cp, "run_job", on_a_stand_in)
    argv = ["campaign", "run", "swap", "--rig", "serial", "--sessions", d, "--override", "J. Smith: checks by hand"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "overridden by J. Smith" in err and "heating: campaign swap trial 1: bundle swap-01-C2-120" in err
    (session,) = tmp_path.rglob("*.h5")
    assert read_session(session).meta("override")["who"] == "J. Smith"


def test_override_is_refused_on_the_simulated_rig(tmp_path, capsys):
    d = str(tmp_path)
    assert main(["campaign", "new", "s", "--grid", "120", "--controllers", "C2", "--cycles", "2", "--sessions", d]) == 0
    assert main(["campaign", "run", "s", "--sessions", d, "--override", "A: B"]) == 2
    assert "--override is for a real rig" in capsys.readouterr().err


def test_a_damaged_trial_session_is_reported_and_nothing_runs_over_it(tmp_path, capsys):
    """A trial file cut short (a full disk, a copy stopped half-way) reads 'damaged' with the reason, and
    `campaign run` stops before that trial with one line (exit 1) instead of a traceback; the file and every
    other trial are left as they were."""
    import hashlib

    d = str(tmp_path)
    assert (
        main(
            ["campaign", "new", "cut", "--grid", "120,140", "--controllers", "C2", "--cycles", "2"] + ["--sessions", d]
        )
        == 0
    )
    assert main(["campaign", "run", "cut", "--sessions", d, "--speed", "max"]) == 0
    first = tmp_path / "cut" / "t01_C2_120C.h5"
    with open(first, "r+b") as fh:
        fh.truncate(first.stat().st_size // 2)
    digest = hashlib.sha256(first.read_bytes()).hexdigest()
    files = sorted(p.name for p in (tmp_path / "cut").iterdir())
    capsys.readouterr()
    assert main(["campaign", "status", "cut", "--sessions", d, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [t["state"] for t in doc["trials"]] == ["damaged", "done"]
    assert doc["next"]["index"] == 1 and "cannot be read" in doc["next"]["why"] and not doc["next"]["keeps_bundle"]
    assert main(["campaign", "run", "cut", "--sessions", d, "--speed", "max"]) == 1
    out = capsys.readouterr().out
    assert "trial 1's session cannot be read" in out and "truncated" in out and "Traceback" not in out
    assert "next: restore trial 1's session" in out
    assert hashlib.sha256(first.read_bytes()).hexdigest() == digest
    assert sorted(p.name for p in (tmp_path / "cut").iterdir()) == files
