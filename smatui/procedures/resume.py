"""Resume a fatigue trial that died (host crash, SIGKILL, power cut) at the cycle after its last completed one.

A resumed run is a new session file linked to the one before it (attributes ``resumed_from`` and
``cycle_offset``: how many of the trial's cycles came before this file). Its cycle numbers start again at 1;
the trial's cycle number is ``cycle_offset + cycle`` (``analysis.sessions`` joins the pieces into one trial).

On the simulated rig the plant's fatigue state must follow the trial, so every fatigue session keeps the
rig's bundle state at each cycle end (``series/rig_state``, written with the cycle row, so a file cut by a
kill holds the state of exactly its last completed cycle). The wire itself is cold after a crash: the
resumed run starts it at room temperature.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

from ..control.listener import ForwardingListener, RunListener
from ..control.loop import RunResult
from ..core.clock import Clock
from ..core.model import ThermalModel
from ..rig.base import Rig
from ..rig.capabilities import SimulatedBundle
from ..store.session import SessionError, read_session
from .checkpoints import RIG_STATE_SERIES
from .fatigue import TrialError, TrialOptions, TrialSpec, named_session_path, run_trial


@dataclass(frozen=True)
class ResumePoint:
    """Where a dead (or stopped) trial goes on: its spec, the cycles already done, the rig state after them."""

    path: Path
    spec: TrialSpec  # with the trial's full planned cycle count
    cycles_done: int  # cycles of the whole trial completed before the resumed run
    sim_state: list | None  # the simulated bundle's state after cycle ``cycles_done`` (None on a real rig)
    metadata: dict

    @property
    def cycles_done_here(self) -> int:
        """The cycles this file itself completed (the trial's before it are in earlier files)."""
        return self.cycles_done - int(self.metadata.get("cycle_offset", 0))

    @property
    def cycles_left(self) -> int:
        return self.spec.cycles - self.cycles_done

    def resumed_spec(self) -> TrialSpec:
        return replace(self.spec, cycles=self.cycles_left)

    def extra_metadata(self) -> dict:
        return {"resumed_from": str(self.path), "cycle_offset": self.cycles_done}


def resume_point(path: str | Path, *, extend_to: int | None = None) -> ResumePoint:
    """Read a session (a dead writer's file included) and say where its trial goes on.

    ``extend_to``: the trial's new total of cycles, to continue a trial past its planned end (a campaign whose
    decay had not settled); a completed session may then be continued too."""
    path = Path(path)
    try:
        session = read_session(path)  # opens with SWMR: the only way a killed writer's file opens
    except SessionError as exc:
        raise TrialError(f"cannot resume from {path}: {exc}") from None
    meta = session.attrs
    if meta.get("protocol") != "fatigue":
        raise TrialError(f"{path} is a '{meta.get('protocol')}' session: only fatigue trials can be resumed")
    if session.status == "completed" and extend_to is None:
        raise TrialError(f"{path} completed its trial: nothing to resume; start a new trial instead")
    offset = int(meta.get("cycle_offset", 0))
    local_done = int(session.cycles["cycle"].max()) if len(session.cycles) else 0
    planned_total = int(meta["cycles_planned"]) + offset if extend_to is None else int(extend_to)
    sim_state = None
    if meta.get("rig", {}).get("backend") == "sim":
        # The plant must go on from a cycle whose state was saved: the last cycle with both rows on disk.
        states = session.series.get(RIG_STATE_SERIES)
        saved = set() if states is None else {int(c) for c in states["cycle"]}
        with_state = [int(c) for c in session.cycles["cycle"] if int(c) in saved]
        local_done = max(with_state, default=0)
        if local_done:
            row = states[states["cycle"] == local_done][-1]
            sim_state = json.loads(row["state"].decode())
        else:
            sim_state = (meta.get("bundle") or {}).get("sim_state")
    done = offset + local_done
    if done >= planned_total:
        raise TrialError(f"{path} already holds all {planned_total} cycles of its trial: nothing to resume")
    gen = dict(meta.get("generator") or {})
    for key in ("controller", "t_set_c", "cycles"):
        gen.pop(key, None)
    spec = TrialSpec(
        controller=str(meta["controller"]),
        t_set_c=float(meta["t_set_c"]),
        cycles=planned_total,
        bundle=str(meta["bundle_id"]),
        channel=int(meta.get("channel", 0)),
        gamma=float((meta.get("supervisor") or {}).get("gamma", 0.15)),
        seed=int(meta.get("seed", 0)),
        hard_limit_c=float(meta.get("hard_limit_c", 250.0)),
        generator_params=gen,
    )
    return ResumePoint(path, spec, done, sim_state, meta)


_PIECE_RE = re.compile(r"^(?P<stem>.+?)_r(?P<k>[0-9]+)$")


def resumed_session_path(point: ResumePoint, sessions_dir: Path, name: str | None = None) -> Path:
    """Where the resumed piece goes: ``name``, else ``<first piece>_r<k>`` with the first free k."""
    if name is not None:
        return named_session_path(sessions_dir, name)
    m = _PIECE_RE.match(point.path.stem)
    stem, k = (m["stem"], int(m["k"]) + 1) if m else (point.path.stem, 1)
    while (Path(sessions_dir) / f"{stem}_r{k}.h5").exists():
        k += 1
    return Path(sessions_dir) / f"{stem}_r{k}.h5"


def resumed_event_message(point: ResumePoint) -> str:
    return f"resumed from {point.path.name} after cycle {point.cycles_done} of {point.spec.cycles}"


class _ResumedListener(ForwardingListener):
    """Writes the ``resumed`` event before the run's own ``start``."""

    def __init__(self, point: ResumePoint, inner: RunListener | None) -> None:
        super().__init__(inner)
        self.point = point

    def on_loop(self, loop) -> None:
        loop.writer.event(0.0, "resumed", resumed_event_message(self.point))
        super().on_loop(loop)


def run_resumed_trial(
    point: ResumePoint,
    rig: Rig,
    clock: Clock,
    model: ThermalModel,
    session_path: Path,
    *,
    options: TrialOptions | None = None,
    listener: RunListener | None = None,
) -> tuple[RunResult, Path]:
    """Run the rest of ``point``'s trial into a new session linked to it (options as for ``run_trial``)."""
    if point.sim_state and isinstance(rig, SimulatedBundle):
        rig.restore_bundle_state(point.sim_state)
    opt = replace(options) if options is not None else TrialOptions()
    opt.extra_metadata = {**(opt.extra_metadata or {}), **point.extra_metadata()}
    return run_trial(
        point.resumed_spec(), rig, clock, model, session_path, options=opt, listener=_ResumedListener(point, listener)
    )
