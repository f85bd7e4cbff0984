"""TUI test helpers: settings with a fake wall clock, no animations, no rig poll, and a rig we can inspect."""

from __future__ import annotations

import asyncio
import inspect
import time
from datetime import datetime, timedelta
from pathlib import Path

import pytest

from smatui.rig.sim import SimulatedRig
from smatui.store.bundles import BundleRecord, BundleRegistry
from smatui.tui.settings import TuiSettings


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """Run ``async def`` tests in a fresh event loop (no asyncio plugin is installed here)."""
    if inspect.iscoroutinefunction(pyfuncitem.obj):
        args = {name: pyfuncitem.funcargs[name] for name in pyfuncitem._fixtureinfo.argnames}
        asyncio.run(pyfuncitem.obj(**args))
        return True
    return None


class FakeNow:
    """Wall-clock time for display and names: starts at a fixed instant, one second per call."""

    def __init__(self, start=datetime(2025, 3, 14, 9, 0, 0), step_s: float = 1.0) -> None:
        self.t, self.step = start, timedelta(seconds=step_s)

    def __call__(self) -> datetime:
        self.t += self.step
        return self.t


class RigBox:
    """Builds the app's rig and keeps it for the test to inspect afterwards."""

    def __init__(self, rig_class: type[SimulatedRig] = SimulatedRig, **rig_kwargs) -> None:
        self.rig_class = rig_class
        self.kwargs = rig_kwargs
        self.rig: SimulatedRig | None = None

    def __call__(self, clock):
        self.rig = self.rig_class(clock=clock, **self.kwargs)
        return self.rig


def make_settings(root: Path, rig_box: RigBox | None = None, step_s: float = 1.0, **kw) -> TuiSettings:
    kw.setdefault("calibration_minutes", 3)
    kw.setdefault("confirm_heating", False)  # the summary dialog has tests of its own (test_heat_off.py)
    return TuiSettings(
        sessions_dir=root / "sessions",
        reports_dir=root / "reports",
        now=FakeNow(step_s=step_s),
        animations=False,
        rig_poll_hz=0,
        rig_factory=rig_box,
        **kw,
    )


def register(root: Path, bundle_id: str = "B01", **fields) -> BundleRecord:
    rec = BundleRecord(
        id=bundle_id,
        thermocouples=fields.pop("thermocouples", ["TC0", "TC1"]),
        limb="L3",
        fabricated="2025-03-10",
        operator="JD",
        registered_at="2025-03-14T08:00:00",
        **fields,
    )
    BundleRegistry(root / "sessions").register(rec)
    return rec


async def wait_for(pilot, cond, timeout_s: float = 30.0, what: str = "condition") -> None:
    """Let the app run until ``cond()`` holds (the procedure threads run meanwhile)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await pilot.pause(0.02)
    await pilot.pause()


def text(widget) -> str:
    """Plain text of a Static (Textual markup, theme variables included, stripped)."""
    from rich.text import Text
    from textual.content import Content

    content = widget.content
    if isinstance(content, (Text, Content)):
        return content.plain
    return Content.from_markup(str(content)).plain
