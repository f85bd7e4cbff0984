"""The demo: the paper's 14-trial campaign on the simulated rig, then the validation lift on two of its
fatigued bundles. Each trial runs in its own process; the results come back as records (nothing prints).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.clock import VirtualClock
from ..core.errors import InputError
from ..core.limits import max_jobs
from ..store.bundles import BundleRecord, BundleRegistry
from ..store.folder import check_sessions_folder
from ..store.session import SessionError
from .fatigue import TrialOptions, TrialSpec, run_trial
from .lift import LIFT_DEFAULTS, run_lift

# The paper's campaign: C1 at 8 and C2 at 6 temperatures spanning about 100-240 degC, 100 cycles each.
DEMO_C1_T_SET = (100.0, 118.0, 130.0, 140.0, 160.0, 175.0, 200.0, 230.0)
DEMO_C2_T_SET = (100.0, 120.0, 140.0, 160.0, 190.0, 220.0)
DEMO_LIFT_BUNDLES = ("D-C1-140", "D-C1-230")


@dataclass(frozen=True)
class DemoTrial:
    bundle: str
    session: str
    status: str
    cycles: int
    controller: str
    t_set_c: float
    sim_state: list = field(repr=False, default_factory=list)


@dataclass(frozen=True)
class DemoLift:
    bundle: str
    session: str
    status: str
    cycles: int
    peaks: list[dict]
    detected: int
    frames: int
    sim_state: list = field(repr=False, default_factory=list)

    @property
    def mean_peak_mm(self) -> float:
        peaks = [p["peak_mm"] for p in self.peaks if p["peak_mm"] is not None]
        return float(np.mean(peaks)) if peaks else float("nan")


def demo_folder(sessions: str | Path) -> Path:
    """The demo's folder, created; refuses one that already holds sessions (nothing is ever overwritten)."""
    folder = Path(sessions)
    if folder.is_dir() and any(folder.glob("*.h5")):
        raise InputError(f"{folder} already holds sessions: choose an empty folder with --sessions")
    try:
        check_sessions_folder(folder)  # a file, read-only or no permission: one line
    except SessionError as exc:
        raise InputError(str(exc)) from None
    return folder


def demo_workers(jobs: int) -> int:
    """Worker processes for ``--jobs``: at least one, at most one per core (more only add memory and switching)."""
    return max(1, min(jobs, max_jobs()))


def demo_jobs(folder: Path, cycles: int) -> list[tuple]:
    jobs = [("C1", t, cycles, str(folder), f"D-C1-{t:g}") for t in DEMO_C1_T_SET]
    return jobs + [("C2", t, cycles, str(folder), f"D-C2-{t:g}") for t in DEMO_C2_T_SET]


def _demo_trial(job: tuple) -> DemoTrial:
    from ..rig.sim import SimulatedRig

    controller, t_set, cycles, folder, bundle = job
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0, bundle_key=bundle)  # a fresh bundle for every trial, as in the paper
    spec = TrialSpec(controller, t_set, cycles, bundle)
    path = Path(folder) / f"{bundle}_fatigue.h5"
    result, path = run_trial(spec, rig, clock, rig.nominal_model(), path,
                             options=TrialOptions(model_source="nominal:sim"))
    rig.close()
    return DemoTrial(bundle, str(path), result.status.value, result.cycles_completed, controller, t_set,
                     rig.export_bundle_state())


def run_demo_trials(folder: Path, cycles: int, jobs: int = 2) -> list[DemoTrial]:
    """The campaign's trials, ``jobs`` side by side; each bundle is registered as fatigued."""
    if cycles < 1:
        raise InputError("--cycles must be a positive whole number")
    with ProcessPoolExecutor(max_workers=demo_workers(jobs)) as pool:
        results = list(pool.map(_demo_trial, demo_jobs(folder, cycles)))
    registry = BundleRegistry(folder)
    for r in results:
        registry.save(BundleRecord(id=r.bundle, state="fatigued", sessions=[r.session], cycles_done=r.cycles,
                                   highest_t_set_c=r.t_set_c, sim_state=r.sim_state,
                                   notes=f"demo: {r.controller} at {r.t_set_c:g} degC"))
    return results


def _demo_lift(job) -> DemoLift:
    from ..rig.plant import LiftParams
    from ..rig.sim import SimulatedRig

    folder, bundle, sim_state, cycles = job
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0, bundle_key=bundle, lift=LiftParams())
    rig.restore_bundle_state(sim_state)
    spec = TrialSpec("C1", LIFT_DEFAULTS["t_set_c"], cycles, bundle, protocol="lift")
    result, path, outcome = run_lift(spec, rig, clock, rig.nominal_model(), Path(folder) / f"{bundle}_lift.h5",
                                     options=TrialOptions(model_source="nominal:sim"))
    return DemoLift(bundle, str(path), result.status.value, result.cycles_completed, outcome.peaks, outcome.detected,
                    outcome.points, rig.export_bundle_state())


def run_demo_lifts(folder: Path, cycles: int, bundles: tuple[str, ...] = DEMO_LIFT_BUNDLES) -> list[DemoLift]:
    """The paper's validation on the demo's fatigued bundles (in parallel, one process each)."""
    registry = BundleRegistry(folder)
    jobs = [(str(folder), b, registry.get(b).sim_state, cycles) for b in bundles]
    with ProcessPoolExecutor(max_workers=len(jobs)) as pool:
        results = list(pool.map(_demo_lift, jobs))
    for r in results:
        registry.record_session(r.bundle, Path(r.session), r.cycles, LIFT_DEFAULTS["t_set_c"], "lift",
                                sim_state=r.sim_state)
    return results
