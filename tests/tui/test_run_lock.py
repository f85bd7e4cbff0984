"""The TUI's fatigue run takes the same per-bundle run lock as `smatui run`: refused while another run holds
the bundle (one line, nothing heated), held for the run, let go on every way out."""

from __future__ import annotations

import pytest

from smatui.cli import main
from smatui.procedures import bench
from smatui.rig.sim import SimulatedRig
from smatui.store.bundles import BundleRegistry
from smatui.tui.app import SmaApp
from smatui.tui.screens.dialogs import ConfirmDialog
from smatui.tui.screens.fatigue import FatigueScreen

from .conftest import RigBox, make_settings, register, text, wait_for


def _free(sessions) -> bool:
    """True when another run could take bundle B01 now (taken and let go at once)."""
    try:
        bench.hold_bundle(BundleRegistry(sessions), "B01").release()
    except bench.BenchError:
        return False
    return True


class DutyRecordingRig(SimulatedRig):
    """The simulated rig, keeping every duty vector it is asked for (a subclass: the compiled rig's methods
    cannot be replaced on an instance)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.asked: list = []

    def set_duties(self, duties) -> None:
        self.asked.append(tuple(duties))
        super().set_duties(duties)


def _record_duties(rig: DutyRecordingRig) -> list:
    """Every duty vector the rig is asked for, from now on."""
    rig.asked.clear()
    return rig.asked


async def _open(pilot, app, cycles="100"):
    app.open_step("fatigue", "B01")
    await pilot.pause()
    screen = app.screen
    assert isinstance(screen, FatigueScreen)
    screen.query_one("#controller").value = "C2"
    screen.query_one("#cycles").value = cycles
    await pilot.pause()
    return screen


async def test_a_bundle_running_elsewhere_is_refused_with_one_line_and_nothing_heats(tmp_path):
    register(tmp_path)
    box = RigBox(DutyRecordingRig)
    sessions = tmp_path / "sessions"
    app = SmaApp(make_settings(tmp_path, box, speed=1.0))
    async with app.run_test(size=(120, 50)) as pilot:
        asked = _record_duties(box.rig)
        screen = await _open(pilot, app)
        with BundleRegistry(sessions).bundle_in_use("B01"):  # e.g. `smatui run --bundle B01` in another terminal
            await pilot.press("ctrl+s")
            await pilot.pause()
            line = text(screen.query_one("#setup-error"))
            assert screen.phase == "setup" and screen.runner is None and not app.busy()
            assert line.startswith("Cannot start: bundle B01 is in use by another run") and "\n" not in line
            assert screen.query_one("#setup-error").has_class("-error")
        assert not any(any(d > 0 for d in duties) for duties in asked)  # the heaters never switched on
        assert box.rig.applied_duties == (0.0, 0.0, 0.0, 0.0)
        assert not list(sessions.glob("*.h5"))  # no session was started

        # The other run ended: the same screen starts now, and holds the bundle while it runs.
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.phase == "running" and box.rig.applied_duties[0] > 0, what="heating")
        assert not _free(sessions)
        assert (
            main(["run", "--controller", "C2", "--t-set", "140", "--bundle", "B01", "--sessions", str(sessions)]) == 2
        )
        await pilot.press("a")
        await pilot.pause()
        await pilot.press("y")
        await wait_for(pilot, lambda: screen.phase == "finished", what="abort", timeout_s=10)
        assert _free(sessions)  # abort: let go


async def test_the_run_lock_is_let_go_when_the_run_finishes(tmp_path, monkeypatch):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))  # the virtual clock: two cycles in a moment
    real, free_during = FatigueScreen.run_procedure, []

    def watched(self, *args):
        free_during.append(_free(tmp_path / "sessions"))
        return real(self, *args)

    monkeypatch.setattr(FatigueScreen, "run_procedure", watched)
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _open(pilot, app, cycles="2")
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.phase == "finished", what="the run's end")
        assert "Run completed" in text(screen.query_one("#run-status"))
        assert free_during == [False]  # held while the run ran
        assert _free(tmp_path / "sessions")


async def test_the_run_lock_is_let_go_when_the_run_raises(tmp_path, monkeypatch):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))

    def broken(self, *args):
        assert not _free(tmp_path / "sessions")  # held while the procedure runs
        raise RuntimeError("the procedure broke")

    monkeypatch.setattr(FatigueScreen, "run_procedure", broken)
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _open(pilot, app)
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.phase == "finished", what="the error")
        assert screen.runner.error is not None and "the procedure broke" in str(screen.runner.error)
        assert _free(tmp_path / "sessions")


async def test_the_run_lock_is_let_go_when_the_app_quits_mid_run(tmp_path):
    register(tmp_path)
    box = RigBox(DutyRecordingRig)
    app = SmaApp(make_settings(tmp_path, box, speed=1.0))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _open(pilot, app)
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: box.rig.applied_duties[0] > 0, what="heating")
        assert not _free(tmp_path / "sessions")
        await pilot.press("ctrl+q")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog)
        await pilot.press("y")
        await pilot.pause()
    assert not screen.runner.running and box.rig.applied_duties == (0.0, 0.0, 0.0, 0.0)
    assert _free(tmp_path / "sessions")


def test_the_hold_is_let_go_from_another_thread_and_only_once(tmp_path):
    import threading

    hold = bench.hold_bundle(BundleRegistry(tmp_path), "B01")
    with pytest.raises(bench.BenchError, match="in use by another run"):
        bench.hold_bundle(BundleRegistry(tmp_path), "B01")
    t = threading.Thread(target=hold.release)  # the TUI takes it in the UI thread, its procedure thread lets go
    t.start()
    t.join()
    assert not hold.held and _free(tmp_path)
    again = bench.hold_bundle(BundleRegistry(tmp_path), "B01")
    hold.release()  # a second release of the old hold must not let the new one go
    assert not _free(tmp_path)
    again.release()
    assert _free(tmp_path)


async def test_a_calibration_takes_the_lock_too(tmp_path):
    """As `smatui calibrate`: refused with one line while another run holds the bundle, nothing heats; once
    free it runs, and lets the bundle go when it ends (held while running: the runner's hold, as tested above)."""
    from smatui.tui.screens.calibration import CalibrationScreen

    register(tmp_path)
    box = RigBox(DutyRecordingRig)
    sessions = tmp_path / "sessions"
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(120, 50)) as pilot:
        asked = _record_duties(box.rig)
        app.open_step("calibrate", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, CalibrationScreen)
        screen.query_one("#minutes").value = "0.5"
        with BundleRegistry(sessions).bundle_in_use("B01"):
            await pilot.press("ctrl+s")
            await pilot.pause()
            line = text(screen.query_one("#cal-status"))
            assert screen.phase == "setup" and screen.runner is None
            assert line.startswith("Cannot start: bundle B01 is in use by another run") and "\n" not in line
        assert not any(any(d > 0 for d in duties) for duties in asked)
        assert not list(sessions.glob("*calibration*.h5"))
        await pilot.press("ctrl+s")  # the other run ended: it starts now (and, at max speed, soon ends)
        await wait_for(pilot, lambda: screen.phase not in ("setup", "running"), timeout_s=60, what="the calibration")
        assert list(sessions.glob("*calibration*.h5"))
        await wait_for(pilot, lambda: _free(sessions), what="the lock let go")
