"""`smatui drill`: the contract (JSON fields, exit status) and the refusals."""

import json

from smatui.cli import main
from smatui.store.bundles import BundleRecord, BundleRegistry


def test_drill_json_contract_and_exit_status(tmp_path, capsys):
    BundleRegistry(tmp_path).save(BundleRecord(id="B07", state="checked"))
    rc = main(["drill", "--fault", "tc-open", "--bundle", "B07", "--sessions", str(tmp_path), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["passed"] is True
    for key in (
        "fault",
        "rig",
        "passed",
        "detected_by",
        "heaters_off_after_s",
        "true_peak_temp_c",
        "reading_peak_c",
        "session",
        "evidence",
        "procedure",
    ):
        assert key in doc
    assert doc["fault"] == "tc-open" and doc["rig"] == "sim" and doc["detected_by"] in ("host", "firmware")
    assert (tmp_path / doc["session"].split("/")[-1]).exists()
    stored = BundleRegistry(tmp_path).get("B07").checks[-1]
    assert stored["step"] == "drill tc-open" and stored["ok"] is True  # the outcome is kept with the bundle


def test_unsafe_drill_is_refused_on_the_real_board(tmp_path, capsys):
    rc = main(["drill", "--rig", "serial", "--fault", "detached-tc", "--sessions", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "stalled-loop, host-killed" in err and err.count("\n") == 1
    assert not list(tmp_path.glob("*.h5"))


def test_unknown_fault_is_one_line(tmp_path, capsys):
    rc = main(["drill", "--fault", "meltdown", "--sessions", str(tmp_path)])
    assert rc == 2 and capsys.readouterr().err.startswith("smatui: error:")


def test_a_drill_on_the_real_board_needs_the_checks_before_the_drills(tmp_path, capsys):
    """Refused before the port is touched (the port does not exist), one line that says what to do."""
    BundleRegistry(tmp_path).save(BundleRecord(id="B01", state="registered"))
    argv = ["drill", "--rig", "serial", "--port", "/dev/null-smatui", "--fault", "stalled-loop", "--bundle", "B01"]
    rc = main([*argv, "--sessions", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "a drill on the real rig is refused" in err and "--override" in err
    assert not list(tmp_path.glob("*.h5"))


def test_a_drill_holds_its_bundle_and_warns_on_the_simulated_rig(tmp_path, capsys):
    registry = BundleRegistry(tmp_path)
    registry.save(BundleRecord(id="B01", state="registered"))
    with registry.bundle_in_use("B01"):  # another run of the bundle, from either front end
        rc = main(["drill", "--fault", "tc-open", "--bundle", "B01", "--sessions", str(tmp_path)])
        err = capsys.readouterr().err
        assert rc == 2 and "B01 is in use by another run" in err and not list(tmp_path.glob("*.h5"))
    rc = main(["drill", "--fault", "tc-open", "--bundle", "B01", "--sessions", str(tmp_path), "--json"])
    err = capsys.readouterr().err
    assert rc == 0 and "on the real rig a drill would be refused" in err
    assert registry.get("B01").checks[-1]["step"] == "drill tc-open"


def test_a_drill_in_a_calibration_is_named_so(tmp_path, capsys):
    BundleRegistry(tmp_path).save(BundleRecord(id="B07", state="checked"))
    rc = main(
        ["drill", "--fault", "detached-tc", "--procedure", "calibration", "--bundle", "B07"]
        + ["--sessions", str(tmp_path), "--json"]
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["procedure"] == "calibration" and doc["details"]["ceiling_c"] == 110.0
    assert rc == (0 if doc["passed"] else 1)  # passes once the calibration's detached-TC watch lands
    assert BundleRegistry(tmp_path).get("B07").checks[-1]["step"] == "drill detached-tc (calibration)"


def test_a_drill_that_has_no_calibration_form_is_refused(tmp_path, capsys):
    rc = main(["drill", "--fault", "tc-open", "--procedure", "calibration", "--sessions", str(tmp_path)])
    assert rc == 2 and "runs in C1" in capsys.readouterr().err
