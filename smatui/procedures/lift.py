"""The 50 g validation lift: C1 cycles on a fatigued bundle while a camera tracks the limb tip.

The trial itself is the ordinary supervised run (``run_trial``) with protocol "lift". Beside it, a
tracker in its own process (``vision.runner.TrackerRunner``) detects the AprilTag on the tip, so its CPU
time never delays the loop. On the simulated rig a synthetic camera renders the simulated tip; the loop
hands it one frame every ``frame_every`` periods. Displacement is measured from the rest pose at the
start of each cycle; missed detections are stored as NaN, never as 0.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..control.listener import ForwardingListener, RunListener
from ..core.clock import Clock
from ..core.model import ThermalModel
from ..rig.base import Rig
from ..rig.capabilities import HasSimulatedTip
from .fatigue import TrialOptions, TrialSpec, run_trial

LIFT_SERIES = "lift"
LIFT_DTYPE = [
    ("t_s", "<f8"),
    ("frame", "<i4"),
    ("cycle", "<i4"),
    ("tag_id", "<i4"),
    ("detected", "u1"),
    ("dx_mm", "<f4"),
    ("dy_mm", "<f4"),
    ("d_mm", "<f4"),
    ("px", "<f4"),
    ("py", "<f4"),
]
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
        if not isinstance(rig, HasSimulatedTip):
            raise ValueError("this rig has no simulated tip: give the camera with --camera DEV|FILE")
        from ..vision.cameras import SceneConfig

        spec = SyntheticSpec(SceneConfig(tag_size_mm=tag_size_mm), live=False)
        return TrackerRunner(spec, tag_size_mm=tag_size_mm, intrinsics=intrinsics, epoch_perf_s=0.0), True
    if clock.is_virtual:
        raise ValueError("a real camera runs in real time: use --speed 1 with --camera on the simulated rig")
    source = int(camera) if camera.isdigit() else camera
    epoch = time.perf_counter() - clock.now()
    return TrackerRunner(VideoSpec(source), tag_size_mm=tag_size_mm, intrinsics=intrinsics, epoch_perf_s=epoch), False


@dataclass(frozen=True)
class LiftOptions:
    """The camera side of a lift."""

    camera: str | None = None  # device index or video file; None: the synthetic camera of the simulated rig
    tag_size_mm: float = DEFAULT_TAG_SIZE_MM
    camera_calib: str | None = None  # camera calibration file; default intrinsics (with a warning) otherwise
    frame_every: int = 2  # synthetic camera: one frame every this many control periods


class LiftListener(RunListener):
    """A run listener that also hears the tracked tip (in the loop's thread, like the rest)."""

    def on_displacement(self, point, cycle: int) -> None:
        """One tracked frame (``vision.tracker.TrackPoint``) and the cycle it belongs to."""


class _LiftRecorder(ForwardingListener):
    """Feeds the synthetic camera, stores the tracked frames in the session, and passes the run on."""

    def __init__(
        self, inner: RunListener, rig: Rig, tracker, synthetic: bool, frame_every: int, outcome: LiftOutcome
    ) -> None:
        super().__init__(inner)
        self.rig, self.tracker, self.synthetic, self.frame_every = rig, tracker, synthetic, frame_every
        self.outcome = outcome
        self.cycles = _CycleOfTime()
        self.k = 0
        self.cycle = None
        self.loop = None
        self.submitted = 0

    def store(self, points) -> None:
        loop, outcome = self.loop, self.outcome
        for p in points:
            c = self.cycles.at(p.t_s)
            row = (
                p.t_s,
                p.index,
                c,
                -1 if p.tag_id is None else p.tag_id,
                int(p.detected),
                p.dx_mm,
                p.dy_mm,
                p.d_mm,
                p.px,
                p.py,
            )
            outcome.points += 1
            outcome.detected += int(p.detected)
            if loop is not None and loop.writer is not None and not loop.writer.closed:
                loop.writer.append_series(LIFT_SERIES, row)
            if isinstance(self.inner, LiftListener):
                self.inner.on_displacement(p, c)

    def on_loop(self, loop) -> None:
        self.loop = loop
        super().on_loop(loop)

    def on_step(self, rec) -> None:
        tracker = self.tracker
        if rec.cycle != self.cycle and rec.phase != 0:
            if self.synthetic:
                # On the virtual clock the tracker lags the loop: let it finish the last cycle's frames first,
                # so the new rest pose applies from exactly this cycle's first frame.
                self.store(tracker.wait_for(self.submitted - self.outcome.points, timeout_s=120.0))
            self.cycle = rec.cycle
            self.cycles.add(rec.t_s, rec.cycle)
            tracker.set_rest(rec.t_s)  # displacement of each cycle from its own rest pose
        if self.synthetic and self.k % self.frame_every == 0:
            dx, dy = self.rig.tip_mm()
            tracker.submit(rec.t_s, dx, dy)
            self.submitted += 1
        self.k += 1
        self.store(tracker.poll())
        super().on_step(rec)

    def on_finish(self) -> None:
        # Heaters are already off: collect what the tracker still holds before the session closes.
        tracker = self.tracker
        if self.synthetic:
            self.store(tracker.wait_for(self.submitted - self.outcome.points, timeout_s=600.0))
        else:
            self.store(tracker.poll(0.5))
        self.outcome.tracker_error = tracker.error
        tracker.stop()
        super().on_finish()


def run_lift(
    spec: TrialSpec,
    rig: Rig,
    clock: Clock,
    model: ThermalModel,
    session_path: Path,
    *,
    lift: LiftOptions | None = None,
    options: TrialOptions | None = None,
    listener: RunListener | None = None,
):
    """Run the validation lift; returns (RunResult, session path, LiftOutcome).

    ``listener`` hears the run; a ``LiftListener`` also hears every tracked frame.
    """
    lift = lift if lift is not None else LiftOptions()
    options = options if options is not None else TrialOptions()
    spec.protocol = "lift"
    tracker, synthetic = make_tracker(rig, clock, lift.camera, lift.tag_size_mm, lift.camera_calib)
    tracker.start()
    outcome = LiftOutcome(intrinsics_warning=getattr(tracker.intrinsics, "warning", None))
    recorder = _LiftRecorder(
        listener if listener is not None else RunListener(), rig, tracker, synthetic, lift.frame_every, outcome
    )
    extra = {
        "lift": {
            "tag_size_mm": lift.tag_size_mm,
            "camera": lift.camera or "synthetic",
            "frame_every": lift.frame_every,
            "camera_calibration": lift.camera_calib,
            "mass_kg": LIFT_DEFAULTS["mass_kg"],
            "intrinsics": tracker.intrinsics.to_dict() if tracker.intrinsics is not None else None,
            "intrinsics_warning": outcome.intrinsics_warning,
        }
    }
    # The lift measures the tip, not force: a load cell that is unplugged for it is no fault.
    trial = dataclasses.replace(
        options,
        extra_metadata={**(options.extra_metadata or {}), **extra},
        extra_series={**(options.extra_series or {}), LIFT_SERIES: LIFT_DTYPE},
        loop_options={"force_required": False, **(options.loop_options or {})},
    )
    try:
        result, path = run_trial(spec, rig, clock, model, session_path, options=trial, listener=recorder)
    finally:
        tracker.stop()
    from ..analysis.lift import peaks_from_session
    from ..store.session import read_session

    outcome.peaks = [
        {"cycle": c, "peak_mm": None if not math.isfinite(v) else round(v, 3)}
        for c, v in peaks_from_session(read_session(path))
    ]
    return result, path, outcome
