"""`smatui calibrate` refuses implausible models: exit 1, one line, no model file, nothing stored with the bundle."""

import json
from pathlib import Path

import numpy as np
import pytest

from smatui.cli import main
from smatui.control.calibration import synthetic_run
from smatui.core.model import ThermalModel
from smatui.store.bundles import BundleRecord, BundleRegistry
from smatui.store.session import read_session

LAB_LOG = Path("/work/shared/data/ezloophw_2limb_2023-4-4_172244.csv")


def pulses_csv(path: Path) -> Path:
    """35 s of three heating pulses on the paper's model: a log that cannot identify the model."""
    duty = np.zeros(175)
    for a in (10, 70, 130):
        duty[a : a + 20] = 0.5
    temp = synthetic_run(ThermalModel.paper(), duty, 0.2, seed=3)
    rows = "\n".join(f"{0.2 * k:.1f},{t:.3f},{u:.2f}" for k, (t, u) in enumerate(zip(temp, duty)))
    path.write_text("t_s,temp_c,duty\n" + rows + "\n")
    return path


def test_a_refused_csv_fit_exits_1_with_one_line_and_writes_no_model(tmp_path, capsys):
    model = tmp_path / "m.json"
    rc = main(["calibrate", "--from-csv", str(pulses_csv(tmp_path / "p.csv")), "--save-model", str(model), "--json"])
    out, err = capsys.readouterr()
    assert rc == 1
    assert not model.exists()
    lines = _said(err)
    assert len(lines) == 1 and lines[0].startswith("smatui: error: calibration refused: ") and "random-PWM" in lines[0]
    doc = json.loads(out)
    assert doc["accepted"] is False
    assert any(c["name"] == "excitation" and not c["ok"] for c in doc["checks"])
    for key in (
        "t_amb_c",
        "alpha1",
        "alpha2",
        "one_step_rmse_c",
        "free_run_rmse_c",
        "samples",
        "method",
        "free_run_rmse_heating_c",
        "peak_error_c",
        "t_max_seen_c",
    ):
        assert key in doc


def test_a_refused_rig_calibration_stores_nothing_with_the_bundle(tmp_path, capsys):
    BundleRegistry(tmp_path).register(BundleRecord(id="B07"))
    model = tmp_path / "m.json"
    # The room reading says 80 degC: no fitted ambient can be near it.
    rc = main(
        [
            "calibrate",
            "--rig",
            "sim",
            "--minutes",
            "3",
            "--sessions",
            str(tmp_path),
            "--bundle",
            "B07",
            "--room-temp-c",
            "80",
            "--save-model",
            str(model),
            "--session",
            "cal",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 1 and "room 80.0 degC (allowed 70.0 to" in err and len(_said(err)) == 1
    assert not model.exists()
    rec = BundleRegistry(tmp_path).get("B07")
    assert rec.model is None and rec.state == "registered"
    # The session keeps the refused fit, for the record.
    assert read_session(tmp_path / "cal.h5").meta("calibration")["accepted"] is False


def test_an_accepted_fit_is_stored_and_feeds_a_run_that_warns_when_extrapolated(tmp_path, capsys):
    BundleRegistry(tmp_path).register(BundleRecord(id="B08"))
    model = tmp_path / "m.json"
    assert (
        main(
            [
                "calibrate",
                "--rig",
                "sim",
                "--minutes",
                "3",
                "--sessions",
                str(tmp_path),
                "--bundle",
                "B08",
                "--ceiling-c",
                "100",
                "--save-model",
                str(model),
            ]
        )
        == 0
    )
    capsys.readouterr()
    doc = json.loads(model.read_text())
    assert doc["accepted"] is True and 95 <= doc["t_max_seen_c"] <= 100.5
    assert BundleRegistry(tmp_path).get("B08").model["t_max_seen_c"] == doc["t_max_seen_c"]
    assert (
        main(
            [
                "run",
                "--controller",
                "C2",
                "--t-set",
                "150",
                "--cycles",
                "1",
                "--bundle",
                "B08",
                "--sessions",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "extrapolated" in err and "--ceiling-c 150" in err
    assert (
        main(
            [
                "run",
                "--controller",
                "C2",
                "--t-set",
                "110",
                "--cycles",
                "1",
                "--bundle",
                "B08",
                "--sessions",
                str(tmp_path),
                "--model",
                str(model),
                "--json",
            ]
        )
        == 0
    )
    assert "extrapolated" not in capsys.readouterr().err


@pytest.mark.skipif(not LAB_LOG.exists(), reason="the lab's logs are not on this machine")
@pytest.mark.parametrize("wire", ["limb0_fwd", "limb0_rev", "limb1_fwd", "limb1_rev"])
def test_the_lab_35_s_log_is_refused(tmp_path, capsys, wire):
    model = tmp_path / "m.json"
    rc = main(["calibrate", "--from-csv", str(LAB_LOG), "--wire", wire, "--save-model", str(model)])
    err = capsys.readouterr().err
    assert rc == 1 and "calibration refused" in err and not model.exists()


def test_run_will_not_use_a_model_file_that_was_refused(tmp_path, capsys):
    main(["calibrate", "--from-csv", str(pulses_csv(tmp_path / "p.csv")), "--json"])
    refused = tmp_path / "refused.json"
    refused.write_text(capsys.readouterr().out)  # what a script might do with the printed JSON
    rc = main(
        [
            "run",
            "--controller",
            "C2",
            "--t-set",
            "120",
            "--cycles",
            "1",
            "--bundle",
            "B09",
            "--sessions",
            str(tmp_path / "s"),
            "--model",
            str(refused),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "refused calibration" in err and "duty changes" in err
    assert not list((tmp_path / "s").glob("*.h5"))


def _said(err: str) -> list[str]:
    """stderr minus what is said before heating (the summary, the interlock's warning in simulation)."""
    return [
        line
        for line in err.strip().splitlines()
        if not line.startswith(("smatui: heating:", "smatui: warning: bundle"))
    ]
