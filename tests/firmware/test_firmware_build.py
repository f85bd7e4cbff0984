"""The AVR build: it links, prints flash/RAM use, and the budget check really fails an oversized image."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from smatui.rig.emulated import APT_PACKAGES, ensure_built, toolchain_problem

FW = Path(__file__).resolve().parents[2] / "firmware"
pytestmark = pytest.mark.emulator


@pytest.fixture(scope="module", autouse=True)
def built():
    problem = toolchain_problem()
    if problem:
        pytest.fail(f"the firmware build needs the AVR toolchain ({problem} missing): apt-get install {APT_PACKAGES}")
    ensure_built()


def size_line(*extra):
    return subprocess.run(["make", "-C", str(FW), "-s", "size", *extra], capture_output=True, text=True, timeout=300)


def test_firmware_fits_its_budget():
    res = size_line()
    assert res.returncode == 0, res.stderr
    m = re.search(r"flash (\d+) bytes .* of 65536 budget\), RAM (\d+) bytes static .* of 4096 budget", res.stdout)
    assert m, res.stdout
    flash, ram = int(m.group(1)), int(m.group(2))
    assert 4000 < flash <= 65536 and 200 < ram <= 4096
    assert (FW / "build" / "smatui_fw.hex").read_text().startswith(":")


def test_budget_check_fails_an_image_that_is_too_big():
    res = size_line("FLASH_BUDGET=4096")
    assert res.returncode != 0 and "exceeds its budget" in res.stderr
    res = size_line("RAM_BUDGET=256")
    assert res.returncode != 0 and "exceeds its budget" in res.stderr
