"""The analysis package stays a pure core: no Textual, no session store, matplotlib only when drawing."""

import subprocess
import sys

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from smatui.analysis.cycles import cycle_maxima
from smatui.core.phases import PHASE_COOL, PHASE_HEAT


def _loaded_by(*modules: str) -> list[str]:
    """Every module a fresh interpreter holds after importing ``modules``."""
    code = f"import sys, {', '.join(modules)}; print(','.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip().split(",")


def test_imports_pull_in_no_ui_store_or_plotting():
    loaded = _loaded_by(
        "smatui.analysis.cycles",
        "smatui.analysis.fits",
        "smatui.analysis.maxlife",
        "smatui.analysis.report",
        "smatui.analysis.importers",
    )
    bad = [
        m
        for m in loaded
        if m.split(".")[0] in ("textual", "matplotlib", "h5py") or m.startswith(("smatui.store", "smatui.tui"))
    ]
    assert bad == []


def test_commands_and_sessions_pull_in_no_front_end_rig_or_procedure():
    """They used to import the CLI (for UsageError), the simulated rig and the procedures (for the demo)."""
    loaded = _loaded_by("smatui.analysis.commands", "smatui.analysis.sessions")
    bad = [
        m
        for m in loaded
        if m.split(".")[0] in ("textual", "matplotlib")
        or m.startswith(("smatui.cli", "smatui.tui", "smatui.procedures", "smatui.rig", "smatui.control"))
    ]
    assert bad == []


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(5, 40), st.integers(0, 30)), min_size=1, max_size=6), st.integers(0, 2**31 - 1))
def test_cycle_maxima_invariants(cycles, seed):
    """For any trajectory: windows lie inside their cycle, removed samples inside the window, max is kept data."""
    rng = np.random.default_rng(seed)
    cyc, ph = [0, 0], [0, 0]
    for v, (heat, cool) in enumerate(cycles, start=1):
        cyc += [v] * (heat + cool)
        ph += [PHASE_HEAT] * heat + [PHASE_COOL] * cool
    n = len(cyc)
    force = rng.normal(1.0, 0.05, n)
    force[rng.integers(0, n, 3)] += 5.0
    cyc, ph = np.array(cyc), np.array(ph)
    res = cycle_maxima(np.arange(n) * 0.2, np.full(n, 100.0), force, cyc, ph, controller="C2")
    assert [r.cycle for r in res] == list(range(1, len(cycles) + 1))
    for r in res:
        inside = np.flatnonzero(cyc == r.cycle)
        assert inside[0] <= r.start < r.stop <= inside[-1] + 1
        assert all(r.start <= i < r.stop for i in r.removed)
        kept = [i for i in range(r.start, r.stop) if i not in r.removed]
        assert r.f_max_n == max(force[kept])
