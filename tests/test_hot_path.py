"""The hot path compiled by mypyc (smatui/core/hot_path.py): in use when built, the same results as its Python source,
and never used once a source has changed since the build."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import smatui
from smatui.core import hot_path
from smatui.core.hot_path import HOT_MODULES, PURE_PYTHON_ENV

# Set where the install had no C compiler: the Python source is all there is, and tests of the build skip.
NO_COMPILER_ENVS = (PURE_PYTHON_ENV,)
PACKAGE = Path(smatui.__file__).resolve().parent


def _require_build() -> None:
    if smatui.HOT_PATH_NOT_COMPILED is None:
        return
    if any(os.environ.get(name) == "1" for name in NO_COMPILER_ENVS):
        pytest.skip(f"the hot path runs from source here: {smatui.HOT_PATH_NOT_COMPILED}")
    pytest.fail(
        f"the compiled hot path is not in use ({smatui.HOT_PATH_NOT_COMPILED}): reinstall with a C compiler "
        f"present (pip install -e '.[test]'; the install log says why mypyc did not build it), or set "
        f"{PURE_PYTHON_ENV}=1 to test the Python source only"
    )


def _python(code: str, *, env: dict | None = None, cwd: Path | None = None, path: Path | None = None):
    full_env = {k: v for k, v in os.environ.items() if k not in NO_COMPILER_ENVS}
    full_env.update(env or {})
    if path is not None:
        full_env["PYTHONPATH"] = str(path)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=full_env, cwd=cwd, timeout=300
    )


def test_every_hot_module_is_the_compiled_one_when_built():
    _require_build()
    import importlib

    for name in HOT_MODULES:
        module = importlib.import_module(name)
        assert not module.__file__.endswith(".py"), f"{name} was imported from its source: {module.__file__}"


# A fault-free trial and one with a fault injected mid-run, each run to its end; printed as digests.
_TRIALS = """
import hashlib, json, sys, tempfile
from pathlib import Path
import smatui
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import Fault, SimulatedRig
from smatui.store.session import read_session
out = {"compiled": smatui.HOT_PATH_NOT_COMPILED is None}
with tempfile.TemporaryDirectory() as d:
    for name, spec, faults in (
        ("c2", TrialSpec("C2", 140.0, 3, "HOT"), ()),
        ("c1", TrialSpec("C1", 175.0, 2, "HOT"), ()),
        ("fault", TrialSpec("C1", 130.0, 3, "HOT"), (Fault("detached_tc", 0, at_s=150.0),)),
    ):
        clock = VirtualClock()
        rig = SimulatedRig(clock, seed=5, faults=faults)
        res, path = run_trial(spec, rig, clock, rig.nominal_model(), Path(d) / f"{name}.h5")
        s = read_session(path)
        out[name] = {
            "status": str(res.status), "reason": res.reason, "samples": res.samples,
            "rows": hashlib.sha256(s.samples.tobytes()).hexdigest(),
            "cycles": hashlib.sha256(s.cycles.tobytes()).hexdigest(),
            "events": [[t, k, m] for t, k, m in res.events],
        }
print(json.dumps(out))
"""


def test_the_compiled_hot_path_gives_its_sources_results_bit_for_bit(tmp_path):
    _require_build()
    compiled = _python(_TRIALS, cwd=tmp_path)
    source = _python(_TRIALS, env={PURE_PYTHON_ENV: "1"}, cwd=tmp_path)
    assert compiled.returncode == 0, compiled.stderr
    assert source.returncode == 0, source.stderr
    got, expected = json.loads(compiled.stdout), json.loads(source.stdout)
    assert got.pop("compiled") is True and expected.pop("compiled") is False
    assert expected["fault"]["status"] == "fault" and expected["c2"]["status"] == "completed"
    assert got == expected


def _copy_package(tmp_path: Path) -> Path:
    root = tmp_path / "site"
    shutil.copytree(PACKAGE, root / "smatui", ignore=shutil.ignore_patterns("__pycache__"))
    return root


_WHICH = (
    "import smatui, smatui.control.loop as l, smatui.rig.sim as s; "
    "print(smatui.HOT_PATH_NOT_COMPILED); print(l.__file__); print(s.__file__)"
)


def test_an_edited_source_is_run_instead_of_the_older_build(tmp_path):
    _require_build()
    root = _copy_package(tmp_path)
    intact = _python(_WHICH, path=root, cwd=tmp_path)
    assert intact.returncode == 0, intact.stderr
    reason, loop_file, sim_file = intact.stdout.splitlines()
    assert reason == "None" and not loop_file.endswith(".py") and not sim_file.endswith(".py")
    assert intact.stderr == ""

    supervisor = root / "smatui" / "control" / "supervisor.py"
    supervisor.write_text(supervisor.read_text() + "\n# edited after the build\n")
    edited = _python(_WHICH, path=root, cwd=tmp_path)
    assert edited.returncode == 0, edited.stderr
    reason, loop_file, sim_file = edited.stdout.splitlines()
    # All of the hot path from source, not only the edited module: compiled code cannot take source classes.
    assert reason == "older than their sources (supervisor.py changed)"
    assert loop_file.endswith("loop.py") and sim_file.endswith("sim.py")
    assert edited.stderr == ""  # quietly: every command's own output stays as it is


def test_pure_python_is_asked_for(tmp_path):
    root = _copy_package(tmp_path)
    run = _python(_WHICH + "; import smatui.rig.plant as p; print(p.__file__)",
                  env={PURE_PYTHON_ENV: "1"}, path=root, cwd=tmp_path)  # fmt: skip
    assert run.returncode == 0, run.stderr
    reason, loop_file, sim_file, plant_file = run.stdout.splitlines()
    assert reason == f"{PURE_PYTHON_ENV}=1" and loop_file.endswith("loop.py") and sim_file.endswith("sim.py")
    assert plant_file.endswith("plant.py")
    assert run.stderr == ""


def _fake_package(tmp_path: Path, built: tuple[str, ...] = HOT_MODULES, record: bool = True) -> Path:
    """The hot modules' sources (copied) and empty stand-ins for their extensions, for the staleness rules."""
    pkg = tmp_path / "pkg"
    suffix = hot_path.importlib.machinery.EXTENSION_SUFFIXES[0]
    for name in HOT_MODULES:
        src = hot_path.source_path(name, pkg)
        src.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(hot_path.source_path(name, PACKAGE), src)
        if name in built:
            src.with_name(src.stem + suffix).write_bytes(b"")
    if record:
        (pkg / hot_path.BUILD_RECORD).write_text(json.dumps(hot_path.source_digests(pkg)))
    return pkg


def test_staleness_rules(tmp_path, monkeypatch):
    monkeypatch.delenv(PURE_PYTHON_ENV, raising=False)
    pkg = _fake_package(tmp_path / "fresh")
    assert hot_path.why_not_compiled(pkg) is None

    sim = hot_path.source_path("smatui.rig.sim", pkg)
    sim.write_text(sim.read_text() + "# changed\n")
    assert hot_path.why_not_compiled(pkg) == "older than their sources (sim.py changed)"

    assert hot_path.why_not_compiled(_fake_package(tmp_path / "none", built=())).startswith("not built")
    partly = hot_path.why_not_compiled(_fake_package(tmp_path / "partly", built=HOT_MODULES[1:]))
    assert partly == f"only partly built ({HOT_MODULES[0]} missing)"
    unrecorded = hot_path.why_not_compiled(_fake_package(tmp_path / "unrecorded", record=False))
    assert unrecorded.startswith(f"its build record {hot_path.BUILD_RECORD} cannot be read")

    damaged = _fake_package(tmp_path / "damaged")
    (damaged / hot_path.BUILD_RECORD).write_text('{"smatui.core.clock": ')  # cut off mid-write
    assert hot_path.why_not_compiled(damaged).startswith(f"its build record {hot_path.BUILD_RECORD} cannot be read")

    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    assert hot_path.why_not_compiled(pkg) == f"{PURE_PYTHON_ENV}=1"
