"""The package type-checks with mypy as pyproject.toml configures it ([tool.mypy] and its per-module overrides).

One mypy run over all of smatui. The overrides are a ratchet: a module's relaxed error codes come off as it is
fixed, and the stricter flags go on where a package already passes them (docs/architecture.md).
"""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_finds_nothing():
    out = subprocess.run(
        [sys.executable, "-m", "mypy", "smatui"],  # the config and the cache (.mypy_cache) are the project's
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, "mypy smatui:\n" + out.stdout + out.stderr
