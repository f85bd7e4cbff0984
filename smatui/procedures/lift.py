"""The 50 g validation lift: C1 cycles on a fatigued bundle while a camera tracks the limb tip.

The trial itself is the ordinary supervised run (``run_trial``) with protocol "lift". Beside it, a
tracker in its own process (``vision.runner.TrackerRunner``) detects the AprilTag on the tip, so its CPU
time never delays the loop. On the simulated rig a synthetic camera renders the simulated tip; the loop
hands it one frame every ``frame_every`` periods. Displacement is measured from the rest pose at the
start of each cycle; missed detections are stored as NaN, never as 0.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.clock import Clock, VirtualClock
from ..control.model import ThermalModel
from ..rig.base import Rig
from .fatigue import TrialSpec, run_trial

LIFT_SERIES = "lift"
LIFT_DTYPE = [("t_s", "<f8"), ("frame", "<i4"), ("cycle", "<i4"), ("tag_id", "<i4"), ("detected", "u1"),
              ("dx_mm", "<f4"), ("dy_mm", "<f4"), ("d_mm", "<f4"), ("px", "<f4"), ("py", "<f4")]
DEFAULT_TAG_SIZE_MM = 25.0
LIFT_DEFAULTS = {"controller": "C1", "t_set_c": 140.0, "cycles": 50, "mass_kg": 0.050}


@dataclass
class LiftOutcome:
    points: int = 0
    detected: int = 0
    tracker_error: str | None = None
    intrinsics_warning: str | None = None
    peaks: list[dict] = field(default_factory=list)


class _CycleOfTime:
    """Which cycle a frame time belongs to (cycles start when the loop says so)."""

    def __init__(self) -> None:
        self.starts: list[tuple[float, int]] = []

    def add(self, t_s: float, cycle: int) -> None:
        self.starts.append((t_s, cycle))

    def at(self, t_s: float) -> int:
        cycle = 0
        for start, c in self.starts:
            if start <= t_s + 1e-9:
                cycle = c
            else:
                break
        return cycle


def make_tracker(rig: Rig, clock: Clock, camera: str | None, tag_size_mm: float, camera_calib: str | None):
    """The tracker for this rig: the synthetic camera on the simulated rig, else a real camera or a video."""
    from ..vision.calibration import load_calibration
    from ..vision.runner import SyntheticSpec, TrackerRunner, VideoSpec

    intrinsics = load_calibration(camera_calib) if camera_calib else None
    if camera is None:
        if not hasattr(rig, "tip_mm"):
            raise ValueError("this rig has no simulated tip: give the camera with --camera DEV|FILE")
        from ..vision.cameras import SceneConfig

        spec = SyntheticSpec(SceneConfig(tag_size_mm=tag_size_mm), live=False)
        return TrackerRunner(spec, tag_size_mm=tag_size_mm, intrinsics=intrinsics, epoch_perf_s=0.0), True
    if clock.is_virtual:
        raise ValueError("a real camera runs in real time: use --speed 1 with --camera on the simulated rig")
    source = int(camera) if camera.isdigit() else camera
    epoch = time.perf_counter() - clock.now()
    return TrackerRunner(VideoSpec(source), tag_size_mm=tag_size_mm, intrinsics=intrinsics, epoch_perf_s=epoch), False


def run_lift(spec: TrialSpec, rig: Rig, clock: Clock, model: ThermalModel, session_path: Path, *,
             camera: str | None = None, tag_size_mm: float = DEFAULT_TAG_SIZE_MM, camera_calib: str | None = None,
             frame_every: int = 2, model_source: str = "given", bundle_record: dict | None = None,
             on_step=None, on_loop=None, on_displacement=None, on_cycle=None, on_event=None):
    """Run the validation lift; returns (RunResult, session path, LiftOutcome)."""
    spec.protocol = "lift"
    tracker, synthetic = make_tracker(rig, clock, camera, tag_size_mm, camera_calib)
    tracker.start()
    outcome = LiftOutcome(intrinsics_warning=getattr(tracker.intrinsics, "warning", None))
    cycles = _CycleOfTime()
    state = {"k": 0, "cycle": None, "loop": None, "submitted": 0}

    def store(points) -> None:
        loop = state["loop"]
        for p in points:
            c = cycles.at(p.t_s)
            row = (p.t_s, p.index, c, -1 if p.tag_id is None else p.tag_id, int(p.detected),
                   p.dx_mm, p.dy_mm, p.d_mm, p.px, p.py)
            outcome.points += 1
            outcome.detected += int(p.detected)
            if loop is not None and loop.writer is not None and not loop.writer.closed:
                loop.writer.append_series(LIFT_SERIES, row)
            if on_displacement is not None:
                on_displacement(p, c)

    def step(rec) -> None:
        if rec.cycle != state["cycle"] and rec.phase != 0:
            if synthetic:
                # On the virtual clock the tracker lags the loop: let it finish the last cycle's frames first,
                # so the new rest pose applies from exactly this cycle's first frame.
                store(tracker.wait_for(state["submitted"] - outcome.points, timeout_s=120.0))
            state["cycle"] = rec.cycle
            cycles.add(rec.t_s, rec.cycle)
            tracker.set_rest(rec.t_s)  # displacement of each cycle from its own rest pose
        if synthetic and state["k"] % frame_every == 0:
            dx, dy = rig.tip_mm()
            tracker.submit(rec.t_s, dx, dy)
            state["submitted"] += 1
        state["k"] += 1
        store(tracker.poll())
        if on_step is not None:
            on_step(rec)

    def finish() -> None:
        # Heaters are already off: collect what the tracker still holds before the session closes.
        if synthetic:
            store(tracker.wait_for(state["submitted"] - outcome.points, timeout_s=600.0))
        else:
            store(tracker.poll(0.5))
        outcome.tracker_error = tracker.error
        tracker.stop()

    def loop_hook(loop) -> None:
        state["loop"] = loop
        if on_loop is not None:
            on_loop(loop)

    extra = {"lift": {"tag_size_mm": tag_size_mm, "camera": camera or "synthetic", "frame_every": frame_every,
                      "camera_calibration": camera_calib, "mass_kg": LIFT_DEFAULTS["mass_kg"],
                      "intrinsics": tracker.intrinsics.to_dict() if tracker.intrinsics is not None else None,
                      "intrinsics_warning": outcome.intrinsics_warning}}
    try:
        result, path = run_trial(spec, rig, clock, model, session_path, model_source=model_source,
                                 bundle_record=bundle_record, on_step=step, on_loop=loop_hook, on_finish=finish,
                                 on_cycle=on_cycle, on_event=on_event,
                                 extra_metadata=extra, extra_series={LIFT_SERIES: LIFT_DTYPE})
    finally:
        tracker.stop()
    from ..analysis.lift import peaks_from_session
    from ..store.session import read_session

    outcome.peaks = [{"cycle": c, "peak_mm": None if not math.isfinite(v) else round(v, 3)}
                     for c, v in peaks_from_session(read_session(path))]
    return result, path, outcome


def _demo_lift(job) -> dict:
    from ..rig.plant import LiftParams
    from ..rig.sim import SimulatedRig

    folder, bundle, sim_state, cycles, draw_seed = job
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0 if draw_seed is None else draw_seed, bundle_key=bundle, lift=LiftParams(),
                       draw_seed=draw_seed)
    rig.restore_bundle_state(sim_state)
    spec = TrialSpec("C1", LIFT_DEFAULTS["t_set_c"], cycles, bundle, protocol="lift")
    result, path, outcome = run_lift(spec, rig, clock, rig.nominal_model(), Path(folder) / f"{bundle}_lift.h5",
                                     model_source="nominal:sim")
    return {"bundle": bundle, "session": str(path), "status": result.status, "cycles": result.cycles_completed,
            "sim_state": rig.export_bundle_state(), "peaks": outcome.peaks, "detected": outcome.detected,
            "frames": outcome.points}


def demo_lifts(folder: Path, registry, bundles: list[str], cycles: int, draw_seed: int | None = None) -> None:
    """The paper's validation on the demo's fatigued bundles (in parallel, one process each)."""
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    print(f"validation lift: {cycles} C1 cycles at 140 degC with 50 g on {', '.join(bundles)} ...", flush=True)
    jobs = [(str(folder), b, registry.get(b).sim_state, cycles, draw_seed) for b in bundles]
    with ProcessPoolExecutor(max_workers=len(jobs)) as pool:
        results = list(pool.map(_demo_lift, jobs))
    for r in results:
        registry.record_session(r["bundle"], Path(r["session"]), r["cycles"], LIFT_DEFAULTS["t_set_c"], "lift",
                                sim_state=r["sim_state"])
        peaks = [p["peak_mm"] for p in r["peaks"] if p["peak_mm"] is not None]
        print(f"  {r['bundle']:>10}: {r['status']}, mean peak {np.mean(peaks):.1f} mm, "
              f"{r['detected']}/{r['frames']} frames detected")
    print(f"validation lifts done in {time.perf_counter() - t0:.1f} s")
