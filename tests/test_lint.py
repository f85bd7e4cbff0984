"""The code passes the linter and the formatter configured in pyproject.toml ([tool.ruff], in the test extra)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args, "smatui", "tests", "benchmarks"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_ruff_finds_nothing():
    out = _ruff("check")
    assert out.returncode == 0, out.stdout + out.stderr


def test_code_is_formatted_and_no_line_is_over_the_limit():
    out = _ruff("format", "--check")
    assert out.returncode == 0, "run `ruff format smatui tests benchmarks`:\n" + out.stdout + out.stderr
