"""Interlocks on the command line: the real rig heats only a checked bundle; the simulated rig warns."""

import json

import h5py

from smatui.cli import main
from smatui.store.bundles import BundleRecord, BundleRegistry


def test_serial_run_of_an_unchecked_bundle_is_refused_before_the_port_is_touched(tmp_path, capsys):
    BundleRegistry(tmp_path).save(BundleRecord(id="B01", state="registered"))
    rc = main(
        [
            "run",
            "--rig",
            "serial",
            "--port",
            "/dev/null-smatui",
            "--controller",
            "C1",
            "--t-set",
            "140",
            "--bundle",
            "B01",
            "--sessions",
            str(tmp_path),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "refused" in err and "--override" in err and err.count("\n") == 1
    assert not list(tmp_path.glob("*.h5"))


def test_serial_calibration_of_an_unchecked_bundle_is_refused(tmp_path, capsys):
    rc = main(
        ["calibrate", "--rig", "serial", "--port", "/dev/null-smatui", "--bundle", "B02", "--sessions", str(tmp_path)]
    )
    assert rc == 2 and "not registered" in capsys.readouterr().err


def test_a_bad_override_is_one_line(tmp_path, capsys):
    rc = main(
        [
            "run",
            "--rig",
            "serial",
            "--controller",
            "C1",
            "--t-set",
            "140",
            "--bundle",
            "B01",
            "--sessions",
            str(tmp_path),
            "--override",
            "nobody",
        ]
    )
    assert rc == 2 and "NAME: REASON" in capsys.readouterr().err


def test_simulated_run_warns_names_the_run_and_records_no_override(tmp_path, capsys):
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
            "B03",
            "--sessions",
            str(tmp_path),
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0
    assert "would be refused" in err  # the simulated rig only warns
    assert "smatui: heating: bundle B03, generator C2, T_SET 120 degC, 1 cycles" in err
    doc = json.loads(out)
    with h5py.File(doc["session"], "r", swmr=True) as f:
        assert "override" not in f.attrs


def test_checked_bundle_runs_without_a_warning(tmp_path, capsys):
    BundleRegistry(tmp_path).save(BundleRecord(id="B04", state="checked"))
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
            "B04",
            "--sessions",
            str(tmp_path),
            "--json",
        ]
    )
    assert rc == 0 and "would be refused" not in capsys.readouterr().err


def test_an_override_is_recorded_in_the_session_with_who_and_why(tmp_path, capsys, monkeypatch):
    import smatui.procedures.interlocks as interlocks

    monkeypatch.setattr(interlocks, "ENFORCING_RIGS", ("serial", "sim"))  # the simulated rig stands in for a board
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
            "B05",
            "--sessions",
            str(tmp_path),
            "--json",
            "--override",
            "Ana Lima: thermocouples checked by hand",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0 and "overridden by Ana Lima" in err
    with h5py.File(json.loads(out)["session"], "r", swmr=True) as f:
        stored = json.loads(f.attrs["override"])
    assert stored["who"] == "Ana Lima" and stored["why"] == "thermocouples checked by hand"
