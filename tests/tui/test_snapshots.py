"""Snapshots of every screen with fixed data and a fake wall clock (no live feed, no poll, no animation).

Regenerate after a deliberate change: python3 -m pytest tests/tui/test_snapshots.py --snapshot-update
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from smatui.analysis.report import TrialRecord, analyse, render_text
from smatui.control.generators import RandomPWMParams
from smatui.control.records import CycleSummary, StepRecord
from smatui.core.clock import VirtualClock
from smatui.core.phases import Phase
from smatui.procedures.calibration import run_calibration
from smatui.procedures.checks import CheckResult
from smatui.procedures.fatigue import TrialSpec
from smatui.rig.sim import SimulatedRig
from smatui.store.bundles import BundleRegistry
from smatui.tui.app import SmaApp
from smatui.tui.messages import CycleDone
from smatui.tui.screens.calibration import measured_vs_predicted
from smatui.tui.screens.dialogs import FaultDialog

from .conftest import RigBox, make_settings, register, wait_for

SIZE = (120, 44)


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative folders: no temporary path on screen
    return Path(".")


def app_for(root) -> SmaApp:
    return SmaApp(make_settings(root, RigBox()))


def records(n: int, t0: float = 0.0, t_set: float = 140.0) -> list[StepRecord]:
    out = []
    for k in range(n):
        t = t0 + 0.2 * k
        x = (t % 60.0) / 60.0
        temp = 30 + (t_set - 30) * math.sin(math.pi * x) ** 2
        force = 1.6 * max(0.0, math.sin(math.pi * x)) ** 4
        u = 0.5 if x < 0.45 else 0.0
        phase = Phase.HEAT if x < 0.3 else Phase.HOLD if x < 0.45 else Phase.COOL
        out.append(
            StepRecord(
                t, (temp, 24.0, 24.1, 23.9), force, u, u, False, int(t // 60) + 1, int(phase), 0.0, (0, 0, 0, 0), 0, k
            )
        )
    return out


def test_home(root, snap_compare):
    register(root)
    rec = register(root, "B02")
    reg = BundleRegistry(root / "sessions")
    rec = reg.get("B02")
    rec.state, rec.cycles_done, rec.highest_t_set_c = "fatigued", 100, 140.0
    reg.save(rec)
    assert snap_compare(app_for(root), terminal_size=SIZE)


def test_register_form(root, snap_compare):
    assert snap_compare(app_for(root), press=["n"], terminal_size=SIZE)


def test_checklist_with_a_failed_check(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("checklist", "B01")
        await pilot.pause()
        s = pilot.app.screen
        for _ in range(9):
            s.status[s.index] = "done"
            s.index += 1
        s.status[s.index] = "failed"
        s.results = ["  pass  thermocouple ch0: 24.0 degC, steady within 0.31 degC"]
        s.failure = CheckResult(
            "heat pulse ch0",
            False,
            "heating ch0 warmed ch1 instead (+0.1 degC on ch0)",
            "heater ch0 and thermocouple ch0 are on different wires: swap the connections, then retry",
        )
        s.redraw()
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


def test_checklist_start(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("checklist", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


@pytest.fixture(scope="module")
def calibration_fit(tmp_path_factory):
    clock = VirtualClock()
    rig = SimulatedRig(clock=clock, seed=0)
    path = tmp_path_factory.mktemp("cal") / "cal.h5"
    fit, status, _ = run_calibration(rig, clock, path, params=RandomPWMParams(duration_s=180.0))
    return fit, measured_vs_predicted(path, fit.model, 0)


def test_calibration_fitted(root, snap_compare, calibration_fit):
    register(root)
    fit, plot = calibration_fit

    async def before(pilot):
        pilot.app.open_step("calibrate", "B01")
        await pilot.pause()
        s = pilot.app.screen
        s.duration_s = 180.0
        s.set_phase("fitted")
        s.show_records(records(300))
        s.show_fit(fit, plot)
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=(120, 60), run_before=before)


def test_calibration_refused(root, snap_compare, calibration_fit):
    """A fit that fails a check: the reason, what to record instead, and only a repeat on offer."""
    from dataclasses import replace

    from smatui.control.calibration import plausibility_checks

    register(root)
    fit, plot = calibration_fit
    refused = replace(fit, checks=tuple(plausibility_checks(fit, room_temp_c=80.0)))

    async def before(pilot):
        pilot.app.open_step("calibrate", "B01")
        await pilot.pause()
        s = pilot.app.screen
        s.duration_s = 180.0
        s.show_records(records(300))
        s.show_fit(refused, plot)
        await pilot.pause()
        assert s.phase == "refused" and not s.check_action("accept", ()) and s.check_action("repeat", ())

    assert snap_compare(app_for(root), terminal_size=(120, 60), run_before=before)


def test_calibration_setup(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("calibrate", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


def test_fatigue_setup(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("fatigue", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


def test_fatigue_running(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("fatigue", "B01")
        await pilot.pause()
        s = pilot.app.screen
        s.show_running(
            TrialSpec("C1", 140.0, 100, "B01"), Path("sessions/B01_fatigue_C1_140C_20250314-090000.h5"), 88.0
        )
        rng = np.random.default_rng(1)
        for v in range(1, 13):
            f = 1.2 + 0.4 * math.exp(-0.2 * v) + rng.normal(0, 0.01)
            s.on_cycle_done(
                CycleDone(CycleSummary(v, 60.0 * (v - 1), 60.0 * v, 141.0, f, 60.0 * v - 20, 0, 0, 300, 0.3))
            )
        s.show_records(records(300, t0=660.0))
        await wait_for(pilot, lambda: s.fit_shown_n == 12, what="decay fit")

    assert snap_compare(app_for(root), terminal_size=(120, 56), run_before=before)


def test_lift_setup(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("lift", "B01")
        await pilot.pause()
        await pilot.press("enter", "enter")

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


def _trials() -> list[TrialRecord]:
    rng = np.random.default_rng(7)
    out = []
    for gen in ("C1", "C2"):
        for t_set, c in ((120, 0.9), (140, 1.2), (160, 1.25), (180, 1.0)):
            v = np.arange(1, 61)
            f = c + 0.5 * np.exp(-0.1 * v) + rng.normal(0, 0.01, v.size)
            out.append(TrialRecord(f"B{t_set}_{gen}", f"B{t_set}", gen, float(t_set), v, f))
    return out


def test_report(root, snap_compare):
    report = analyse(_trials(), rule="paper")  # the layout, not the rule

    async def before(pilot):
        pilot.app.open_step("report")
        await pilot.pause()
        pilot.app.screen.show_report(report, render_text(report))
        pilot.app.screen.query_one("#out-dir").value = "/lab/smatui/reports"  # the real default is the tmp path
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=(160, 60), run_before=before)


def test_help(root, snap_compare):
    assert snap_compare(app_for(root), press=["f1"], terminal_size=SIZE)


def test_fault_dialog(root, snap_compare):
    async def before(pilot):
        pilot.app.push_screen(
            FaultDialog(
                "Thermocouple fault",
                "thermocouple on channel 0 reports TC_OPEN",
                "check its connection, then restart the run",
                "The run has stopped, heaters are off and the session is saved.",
            )
        )
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


def test_lift_running(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("lift", "B01")
        await pilot.pause()
        s = pilot.app.screen
        s.show_running(
            TrialSpec("C1", 140.0, 50, "B01", protocol="lift"),
            Path("sessions/B01_lift_C1_140C_20250314-090000.h5"),
            70.0,
        )
        for v in range(1, 4):
            s.on_cycle_done(
                CycleDone(CycleSummary(v, 70.0 * (v - 1), 70.0 * v, 140.5, math.nan, math.nan, 0, 0, 350, 0.3))
            )
        s.show_records(records(300, t0=210.0))
        for v in range(1, 4):
            s.add_displacement(
                (70.0 * (v - 1) + 0.4 * k, (28.5 + 0.3 * v) * min(1.0, k / 20) if k < 120 else 0.0, v)
                for k in range(170)
            )
        s.pull_live()
        s.show_peaks()
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=(120, 56), run_before=before)


def test_quit_confirmation(root, snap_compare):
    async def before(pilot):
        from smatui.tui.screens.dialogs import ConfirmDialog

        pilot.app.push_screen(
            ConfirmDialog(
                "A run is in progress. Quit anyway? Every heater goes off and the "
                "session is closed with what was recorded.",
                "Quit",
                "Keep running",
            )
        )
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SIZE, run_before=before)


# --- every screen usable at 80x24 (issue 13.16) ------------------------------------------------------------
SMALL = (80, 24)


def test_small_home(root, snap_compare):
    register(root)
    assert snap_compare(app_for(root), terminal_size=SMALL)


def test_small_register_error_is_visible(root, snap_compare):
    assert snap_compare(app_for(root), press=["n", "ctrl+s"], terminal_size=SMALL)


def test_small_checklist(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("checklist", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SMALL, run_before=before)


def test_small_calibration_setup(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("calibrate", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SMALL, run_before=before)


def test_small_fatigue_setup(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("fatigue", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SMALL, run_before=before)


def test_small_fatigue_running(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("fatigue", "B01")
        await pilot.pause()
        s = pilot.app.screen
        s.show_running(
            TrialSpec("C1", 140.0, 100, "B01"), Path("sessions/B01_fatigue_C1_140C_20250314-090000.h5"), 88.0
        )
        for v in range(1, 10):
            f = 1.2 + 0.4 * math.exp(-0.2 * v)
            s.on_cycle_done(
                CycleDone(CycleSummary(v, 60.0 * (v - 1), 60.0 * v, 141.0, f, 60.0 * v - 20, 0, 0, 300, 0.3))
            )
        s.show_records(records(300, t0=540.0))
        await wait_for(pilot, lambda: s.fit_shown_n == 9, what="decay fit")

    assert snap_compare(app_for(root), terminal_size=SMALL, run_before=before)


def test_small_lift_setup(root, snap_compare):
    register(root)

    async def before(pilot):
        pilot.app.open_step("lift", "B01")
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SMALL, run_before=before)


def test_small_report(root, snap_compare):
    report = analyse(_trials())

    async def before(pilot):
        pilot.app.open_step("report")
        await pilot.pause()
        pilot.app.screen.show_report(report, render_text(report))
        pilot.app.screen.query_one("#out-dir").value = "/lab/smatui/reports"
        await pilot.pause()

    assert snap_compare(app_for(root), terminal_size=SMALL, run_before=before)


def test_small_help(root, snap_compare):
    assert snap_compare(app_for(root), press=["f1"], terminal_size=SMALL)
