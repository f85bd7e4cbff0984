"""The firmware's C core, compiled for the host (gcc with ASan/UBSan): shared vectors, decoder fuzz, protection."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

FW = Path(__file__).resolve().parents[2] / "firmware"


def test_c_core_host_tests_pass():
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.fail("the firmware host tests need gcc and make: apt-get install build-essential")
    res = subprocess.run(["make", "-C", str(FW), "-s", "test"], capture_output=True, text=True, timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    m = re.search(r"(\d+) checks, (\d+) failures", out)
    assert m and int(m.group(1)) > 150 and m.group(2) == "0", out
    # The run really covered the shared vectors and both fuzzers.
    assert re.search(r"vectors: (\d+) checked", out) and int(re.search(r"vectors: (\d+)", out).group(1)) >= 20
    assert "fuzz noise" in out and "fuzz corrupted: 3000 streams" in out
