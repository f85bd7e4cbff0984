"""The hot path (the control loop and the simulated rig), compiled by mypyc from its own Python source.

``setup.py`` compiles ``HOT_MODULES`` with mypyc where the install can (a C compiler, and mypy at build time),
which makes a simulated trial about three times faster (benchmarks/sim_speed.py). The code is the same either way:
the compiled module is built from the ``.py`` beside it, and without a compiler the install goes on with the
Python source alone.

Python imports an extension module before a source file of the same name, so an edited ``.py`` would be shadowed
by an older build. The build therefore records each source's SHA-256 (``BUILD_RECORD``), and ``use_source_if_stale``
(run when smatui is imported, before any of these modules is) loads every hot module from its source when one of
them no longer matches; ``smatui.HOT_PATH_NOT_COMPILED`` then says why, and tests/test_hot_path.py fails with it.
All or none: compiled modules check the classes they are handed against their own compiled ones, so a compiled
loop cannot take a Supervisor built from source.
``SMATUI_PURE_PYTHON=1`` runs the source on purpose, e.g. to debug or profile it.

Only the standard library here: setup.py reads this file before smatui is installed.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from pathlib import Path

#: Compiled together, in one group (smatui/_hot__mypyc.*): the simulated trial's every-period code.
HOT_MODULES = (
    "smatui.core.clock",
    "smatui.control.records",
    "smatui.control.supervisor",
    "smatui.control.generators",
    "smatui.control.plausibility",
    "smatui.control.heat_watch",
    "smatui.control.heat_rise",
    "smatui.control.fault_rules",
    "smatui.control.loop",
    "smatui.rig.plant",
    "smatui.rig.sim",
    "smatui.store.rows",
)
GROUP_NAME = "smatui._hot"
BUILD_RECORD = "_hot_sources.json"  # in smatui/, written by setup.py's build: {module: sha256 of its source}
PURE_PYTHON_ENV = "SMATUI_PURE_PYTHON"

_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # smatui/


def source_path(module: str, package_dir: Path = _PACKAGE_DIR) -> Path:
    """The .py file of ``module`` (a name in HOT_MODULES) inside the package directory."""
    parts = module.split(".")[1:]
    return package_dir.joinpath(*parts[:-1], parts[-1] + ".py")


def compiled_path(module: str, package_dir: Path = _PACKAGE_DIR) -> Path | None:
    """The compiled extension of ``module`` beside its source, or None when there is none."""
    src = source_path(module, package_dir)
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = src.with_name(src.stem + suffix)
        if candidate.exists():
            return candidate
    return None


def source_digests(package_dir: Path = _PACKAGE_DIR) -> dict[str, str]:
    """{module: SHA-256 of its source} for every hot module: what a build records."""
    return {m: hashlib.sha256(source_path(m, package_dir).read_bytes()).hexdigest() for m in HOT_MODULES}


def why_not_compiled(package_dir: Path = _PACKAGE_DIR) -> str | None:
    """None when the compiled hot path can be used as it is; otherwise why not, in one line."""
    if pure_python_requested():
        return f"{PURE_PYTHON_ENV}=1"
    missing = [m for m in HOT_MODULES if compiled_path(m, package_dir) is None]
    if len(missing) == len(HOT_MODULES):
        return "not built (the install had no C compiler or no mypy)"
    if missing:
        return f"only partly built ({', '.join(missing)} missing)"
    try:
        recorded = json.loads((package_dir / BUILD_RECORD).read_text())
    except (OSError, ValueError) as exc:
        return f"its build record {BUILD_RECORD} cannot be read ({exc})"
    changed = [m for m, digest in source_digests(package_dir).items() if recorded.get(m) != digest]
    if changed:
        return "older than their sources (" + ", ".join(source_path(m, package_dir).name for m in changed) + " changed)"
    return None


class _SourceFirst(importlib.abc.MetaPathFinder):
    """Finds the hot modules' .py files, ahead of the compiled extensions beside them."""

    def __init__(self, package_dir: Path) -> None:
        self._paths = {m: source_path(m, package_dir) for m in HOT_MODULES}

    def find_spec(self, fullname, path=None, target=None):
        src = self._paths.get(fullname)
        return importlib.util.spec_from_file_location(fullname, src) if src is not None else None


def use_source_if_stale() -> str | None:
    """Load every hot module from source when the compiled ones cannot be used; returns why (None: compiled).

    Called by smatui/__init__.py, before any hot module is imported.
    """
    reason = why_not_compiled()
    if reason is not None and any(compiled_path(m) is not None for m in HOT_MODULES):
        # There is a build, and it must not be used. Quietly: the reason is smatui.HOT_PATH_NOT_COMPILED, which
        # tests/test_hot_path.py and benchmarks/sim_speed.py show (a warning here would add a line to every
        # command's output, whose errors are one line).
        sys.meta_path.insert(0, _SourceFirst(_PACKAGE_DIR))
    return reason


def pure_python_requested() -> bool:
    """SMATUI_PURE_PYTHON=1: every hot module from its Python source, whatever is built."""
    return os.environ.get(PURE_PYTHON_ENV) == "1"
