"""`smatui calibrate` keeps the bundle's book as the TUI's calibration does (run_service.BundleSession): the
simulated wires go on with the fatigue they had, and the finished run is in the bundle's history."""

from smatui.cli import main
from smatui.core.clock import VirtualClock
from smatui.procedures import bench
from smatui.store.bundles import BundleRecord, BundleRegistry

ARGS = ["calibrate", "--rig", "sim", "--minutes", "1", "--session", "cal"]


def test_a_registered_bundle_keeps_its_fatigue_and_the_run_in_its_history(tmp_path, capsys):
    fresh = bench.open_rig("sim", VirtualClock(), bundle="B09").export_bundle_state()
    aged = [{**wire, "cycles_seen": 500} for wire in fresh]  # a bundle that has run 500 cycles
    registry = BundleRegistry(tmp_path)
    registry.register(BundleRecord(id="B09", state="checked", sim_state=aged))
    assert main([*ARGS, "--bundle", "B09", "--sessions", str(tmp_path)]) in (0, 1)  # a fit, accepted or not
    capsys.readouterr()
    record = registry.get("B09")
    assert str(tmp_path / "cal.h5") in record.sessions and record.cycles_done == 0
    assert all(wire["cycles_seen"] >= 500 for wire in record.sim_state)  # restored, then recorded with the run


def test_an_unregistered_id_gets_no_registry_record(tmp_path, capsys):
    main([*ARGS, "--sessions", str(tmp_path)])  # the default bundle, 'unregistered'
    capsys.readouterr()
    assert (tmp_path / "cal.h5").exists() and BundleRegistry(tmp_path).load() == {}
