"""The demo: the paper's 14-trial campaign on the simulated rig, then the validation lift on two of its
fatigued bundles. Each trial runs in its own process; the results come back as records (nothing prints).

``seed`` picks the bundles' draws and the sensor noise (None keeps the historical draws).
``compare_with_plant`` puts the simulated plant's own noise-free long-life force
(``rig.plant.long_life_curve_n``) beside what the report measured, and reads the plant's curve by the
report's own rule, so anyone can see whether the analysis recovers it.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.maxlife_curve import GRID_STEP_C, plateau_onset
from ..core.clock import VirtualClock
from ..core.errors import InputError
from ..core.limits import max_jobs
from ..rig.plant import PlantParams, long_life_curve_n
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


def demo_jobs(folder: Path, cycles: int, seed: int | None = None) -> list[tuple]:
    jobs = [("C1", t, cycles, str(folder), f"D-C1-{t:g}", seed) for t in DEMO_C1_T_SET]
    return jobs + [("C2", t, cycles, str(folder), f"D-C2-{t:g}", seed) for t in DEMO_C2_T_SET]


def _sim_rig(bundle: str, seed: int | None, **kw):
    """A fresh simulated bundle; ``seed`` draws its properties and noise (None: the historical draw)."""
    from ..rig.sim import SimulatedRig

    return SimulatedRig(VirtualClock(), seed=0 if seed is None else seed, bundle_key=bundle, draw_seed=seed, **kw)


def _demo_trial(job: tuple) -> DemoTrial:
    controller, t_set, cycles, folder, bundle, seed = job
    rig = _sim_rig(bundle, seed)  # a fresh bundle for every trial, as in the paper
    clock = rig.clock
    spec = TrialSpec(controller, t_set, cycles, bundle, seed=0 if seed is None else seed)
    path = Path(folder) / f"{bundle}_fatigue.h5"
    result, path = run_trial(
        spec, rig, clock, rig.nominal_model(), path, options=TrialOptions(model_source="nominal:sim")
    )
    rig.close()
    return DemoTrial(
        bundle, str(path), result.status.value, result.cycles_completed, controller, t_set, rig.export_bundle_state()
    )


def run_demo_trials(folder: Path, cycles: int, jobs: int = 2, seed: int | None = None) -> list[DemoTrial]:
    """The campaign's trials, ``jobs`` side by side; each bundle is registered as fatigued."""
    if cycles < 1:
        raise InputError("--cycles must be a positive whole number")
    if seed is not None and seed < 0:
        raise InputError("--seed must be a whole number >= 0")
    with ProcessPoolExecutor(max_workers=demo_workers(jobs)) as pool:
        results = list(pool.map(_demo_trial, demo_jobs(folder, cycles, seed)))
    registry = BundleRegistry(folder)
    for r in results:
        registry.save(
            BundleRecord(
                id=r.bundle,
                state="fatigued",
                sessions=[r.session],
                cycles_done=r.cycles,
                highest_t_set_c=r.t_set_c,
                sim_state=r.sim_state,
                notes=f"demo: {r.controller} at {r.t_set_c:g} degC",
            )
        )
    return results


def _demo_lift(job) -> DemoLift:
    from ..rig.plant import LiftParams

    folder, bundle, sim_state, cycles, seed = job
    rig = _sim_rig(bundle, seed, lift=LiftParams())  # the same draw as in its fatigue trial
    clock = rig.clock
    rig.restore_bundle_state(sim_state)
    spec = TrialSpec("C1", LIFT_DEFAULTS["t_set_c"], cycles, bundle, protocol="lift")
    result, path, outcome = run_lift(
        spec,
        rig,
        clock,
        rig.nominal_model(),
        Path(folder) / f"{bundle}_lift.h5",
        options=TrialOptions(model_source="nominal:sim"),
    )
    return DemoLift(
        bundle,
        str(path),
        result.status.value,
        result.cycles_completed,
        outcome.peaks,
        outcome.detected,
        outcome.points,
        rig.export_bundle_state(),
    )


def run_demo_lifts(
    folder: Path, cycles: int, bundles: tuple[str, ...] = DEMO_LIFT_BUNDLES, seed: int | None = None
) -> list[DemoLift]:
    """The paper's validation on the demo's fatigued bundles (in parallel, one process each)."""
    registry = BundleRegistry(folder)
    jobs = [(str(folder), b, registry.get(b).sim_state, cycles, seed) for b in bundles]
    with ProcessPoolExecutor(max_workers=len(jobs)) as pool:
        results = list(pool.map(_demo_lift, jobs))
    for r in results:
        registry.record_session(
            r.bundle, Path(r.session), r.cycles, LIFT_DEFAULTS["t_set_c"], "lift", sim_state=r.sim_state
        )
    return results


# --- the plant's own answer ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PlantRow:
    controller: str
    t_set_c: float
    session: str
    plant_f_inf_n: float
    measured_f_inf_n: float | None
    measured_ci_n: tuple[float, float] | None
    suspect: bool


@dataclass(frozen=True)
class PlantComparison:
    rows: tuple[PlantRow, ...]
    plant_recommended_c: float | None
    plant_tol_n: float
    recommended_c: float | None
    recommended_ci_c: tuple[float, float] | None
    message: str

    def to_json(self) -> dict:
        return {
            "plant_recommended_c": self.plant_recommended_c,
            "plant_tol_n": self.plant_tol_n,
            "plant_curve": [
                {
                    "controller": r.controller,
                    "t_set_c": r.t_set_c,
                    "session": r.session,
                    "plant_f_inf_n": round(r.plant_f_inf_n, 4),
                    "measured_f_inf_n": None if r.measured_f_inf_n is None else round(r.measured_f_inf_n, 4),
                    "measured_ci_n": None if r.measured_ci_n is None else [round(x, 4) for x in r.measured_ci_n],
                    "suspect": r.suspect,
                }
                for r in self.rows
            ],
        }


def plant_recommended_c(params: PlantParams, t_lo_c: float, t_hi_c: float) -> tuple[float | None, float]:
    """The report's rule applied to the plant's own noise-free curve over the tested range; (T, tol)."""
    grid = np.arange(t_lo_c, t_hi_c + GRID_STEP_C / 2, GRID_STEP_C)
    onset, tol, rising = plateau_onset(grid, long_life_curve_n(params, grid))
    return (None if rising else float(round(onset))), tol


def compare_with_plant(report, params: PlantParams | None = None) -> PlantComparison:
    """The plant's noise-free F_inf beside each measured trial of ``report``, and both recommendations."""
    params = params or PlantParams()
    suspects = set(report.suspect_sessions)
    rows = []
    for ta in report.trials:
        r, f = ta.record, ta.fit
        rows.append(
            PlantRow(
                r.controller,
                r.t_set_c,
                r.session,
                long_life_curve_n(params, [r.t_set_c])[0],
                f.f_inf_n,
                tuple(f.f_inf_ci_n) if f.f_inf_ci_n else None,
                r.session in suspects,
            )
        )
    temps = [r.t_set_c for r in rows]
    plant_c, tol = plant_recommended_c(params, min(temps), max(temps)) if temps else (None, float("nan"))
    ml = report.max_life
    return PlantComparison(tuple(rows), plant_c, tol, ml.recommended_c, report.recommended_ci_c, ml.message)


def analyse_demo(trials: list[DemoTrial], params: PlantParams | None = None) -> PlantComparison:
    """The report (curve rule) over the campaign's sessions, beside the plant's own curve."""
    from ..analysis.report import analyse
    from ..analysis.sessions import load_trials

    records, _skipped, _others = load_trials([t.session for t in trials], protocols=("fatigue",))
    return compare_with_plant(analyse(records), params)
