"""The paper's campaign on the simulated rig, and the plant's own answer to compare the analysis with.

``run_campaign`` runs C1 at 8 and C2 at 6 temperatures (100 cycles, a fresh bundle each, side by side in
processes); ``seed`` picks the bundles' draws and the sensor noise, None keeps the historical draws.
``compare_with_plant`` puts the simulated plant's noise-free long-life force (``rig.plant.long_life_curve_n``)
beside what the report measured, and reads the plant's curve by the report's own rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis.maxlife_curve import GRID_STEP_C, plateau_onset
from ..rig.plant import PlantParams, long_life_curve_n

# The paper's campaign: C1 at 8 and C2 at 6 temperatures spanning about 100-240 degC, 100 cycles each.
DEMO_C1_T_SET = (100.0, 118.0, 130.0, 140.0, 160.0, 175.0, 200.0, 230.0)
DEMO_C2_T_SET = (100.0, 120.0, 140.0, 160.0, 190.0, 220.0)


def demo_bundle(controller: str, t_set_c: float) -> str:
    return f"D-{controller}-{t_set_c:g}"


def campaign_jobs(folder, cycles: int, seed: int | None = None, c1=DEMO_C1_T_SET, c2=DEMO_C2_T_SET) -> list[tuple]:
    jobs = [("C1", t, cycles, str(folder), demo_bundle("C1", t), seed) for t in c1]
    return jobs + [("C2", t, cycles, str(folder), demo_bundle("C2", t), seed) for t in c2]


def run_demo_trial(job: tuple) -> dict:
    """One trial on a fresh simulated bundle (a module-level function, so a process pool can run it)."""
    from ..control.clock import VirtualClock
    from ..rig.sim import SimulatedRig
    from .fatigue import TrialSpec, run_trial

    controller, t_set, cycles, folder, bundle, seed = job
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0 if seed is None else seed, bundle_key=bundle, draw_seed=seed)
    spec = TrialSpec(controller, t_set, cycles, bundle, seed=0 if seed is None else seed)
    path = Path(folder) / f"{bundle}_fatigue.h5"
    result, path = run_trial(spec, rig, clock, rig.nominal_model(), path, model_source="nominal:sim")
    rig.close()
    return {"bundle": bundle, "session": str(path), "status": result.status, "cycles": result.cycles_completed,
            "sim_state": rig.export_bundle_state(), "controller": controller, "t_set_c": t_set}


def run_campaign(jobs: list[tuple], workers: int = 2) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        return list(pool.map(run_demo_trial, jobs))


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
        return {"plant_recommended_c": self.plant_recommended_c, "plant_tol_n": self.plant_tol_n,
                "plant_curve": [{"controller": r.controller, "t_set_c": r.t_set_c, "session": r.session,
                                 "plant_f_inf_n": round(r.plant_f_inf_n, 4),
                                 "measured_f_inf_n": None if r.measured_f_inf_n is None else round(r.measured_f_inf_n, 4),
                                 "measured_ci_n": None if r.measured_ci_n is None else [round(x, 4) for x in r.measured_ci_n],
                                 "suspect": r.suspect} for r in self.rows]}


def plant_recommended_c(params: PlantParams, t_lo_c: float, t_hi_c: float) -> tuple[float | None, float]:
    """The report's rule applied to the plant's own noise-free curve over the tested range; (T, tol)."""
    grid = np.arange(t_lo_c, t_hi_c + GRID_STEP_C / 2, GRID_STEP_C)
    onset, tol, rising = plateau_onset(grid, long_life_curve_n(params, grid))
    return (None if rising else float(round(onset))), tol


def compare_with_plant(report, params: PlantParams | None = None) -> PlantComparison:
    """The plant's noise-free F_inf beside each measured trial, and both recommendations."""
    params = params or PlantParams()
    suspects = set(report.suspect_sessions)
    rows = []
    for ta in report.trials:
        r, f = ta.record, ta.fit
        rows.append(PlantRow(r.controller, r.t_set_c, r.session, long_life_curve_n(params, [r.t_set_c])[0],
                             f.f_inf_n, tuple(f.f_inf_ci_n) if f.f_inf_ci_n else None, r.session in suspects))
    temps = [r.t_set_c for r in rows]
    plant_c, tol = plant_recommended_c(params, min(temps), max(temps)) if temps else (None, float("nan"))
    ml = report.max_life
    return PlantComparison(tuple(rows), plant_c, tol, ml.recommended_c, report.recommended_ci_c, ml.message)
