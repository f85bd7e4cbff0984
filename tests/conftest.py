"""Suite-wide: how the tests share this machine when pytest-xdist runs them side by side (README, "Tests")."""

from __future__ import annotations

from pathlib import Path

import pytest

_FIRMWARE_TESTS = Path(__file__).parent / "firmware"


def _uses_a_module_fixture(item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs and defs[-1].scope == "module" for defs in info.name2fixturedefs.values())


def pytest_collection_modifyitems(config, items):
    """Groups for ``--dist loadgroup``: the tests of a group run on one worker, one after the other.

    - Every test that builds or runs the firmware (marked `emulator`, or in tests/firmware/): they share
      firmware/build/, and each emulated board runs in real time, so two side by side would only compete for a core.
    - The tests of a module that share a module-scoped fixture (a demo campaign, recorded sessions): on two workers
      the fixture would be built twice.
    """
    for item in items:
        if item.get_closest_marker("emulator") or _FIRMWARE_TESTS in item.path.parents:
            item.add_marker(pytest.mark.xdist_group("firmware"))
        elif _uses_a_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
