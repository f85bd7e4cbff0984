"""`smatui run` loads scipy and matplotlib only when it needs them, never before the loop starts heating
(issue 14: start-up was about 0.9 s of imports). Measured by benchmarks/startup_imports.py."""

import json
import subprocess
import sys

PROBE = r"""
import json, sys
import smatui.control.loop as loop

seen = {}
original = loop.ControlLoop.run

def run(self):
    seen["at_loop_start"] = sorted(
        name for name in ("scipy", "matplotlib") if any(m == name or m.startswith(name + ".") for m in sys.modules)
    )
    return original(self)

loop.ControlLoop.run = run
from smatui.cli import main

code = main(sys.argv[1:])
print(json.dumps({"code": code, **seen}))
"""


def run_probe(tmp_path, *args) -> dict:
    argv = ["run", "--sessions", str(tmp_path), "--quiet", "--speed", "max", *args]
    out = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_fatigue_run_starts_heating_without_scipy_or_matplotlib(tmp_path):
    doc = run_probe(tmp_path, "--controller", "C2", "--t-set", "140", "--cycles", "2", "--bundle", "B01")
    assert doc["code"] == 0 and doc["at_loop_start"] == []


def test_a_run_that_will_stop_when_settled_loads_scipy_first_but_never_matplotlib(tmp_path):
    """Its end-of-test rule fits during the run, so scipy is imported up front, with Ctrl+C held back
    (cli.common.import_native_modules: an interrupt inside a compiled module's initialisation would kill the
    interpreter at exit); matplotlib is only ever for the report's figures."""
    doc = run_probe(
        tmp_path, "--controller", "C1", "--t-set", "130", "--cycles", "2", "--bundle", "B02", "--stop-when-settled"
    )
    assert doc["code"] == 0 and doc["at_loop_start"] == ["scipy"]
