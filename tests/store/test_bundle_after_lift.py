"""A lifted bundle is no longer fresh (issue 13.10)."""

from smatui.store.bundles import BundleRecord, BundleRegistry


def test_a_lift_moves_a_calibrated_bundle_to_lifted(tmp_path):
    reg = BundleRegistry(tmp_path)
    reg.register(BundleRecord(id="B01", state="calibrated"))
    reg.record_session("B01", tmp_path / "lift.h5", 50, 140.0, "lift")
    rec = reg.get("B01")
    assert rec.state == "lifted" and rec.cycles_done == 50


def test_an_aborted_lift_with_no_cycles_leaves_the_bundle_fresh(tmp_path):
    reg = BundleRegistry(tmp_path)
    reg.register(BundleRecord(id="B01", state="calibrated"))
    reg.record_session("B01", tmp_path / "lift.h5", 0, 140.0, "lift")
    assert reg.get("B01").state == "calibrated"
