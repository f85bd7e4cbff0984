"""Resume a fatigue trial that died (host crash, SIGKILL, power cut) at the cycle after its last completed one.

A resumed run is a new session file linked to the one before it (attributes ``resumed_from`` and
``cycle_offset``: how many of the trial's cycles came before this file). Its cycle numbers start again at 1;
the trial's cycle number is ``cycle_offset + cycle`` (``analysis.sessions`` joins the pieces into one trial).

On the simulated rig the plant's fatigue state must follow the trial, so every fatigue session keeps the
rig's bundle state at each cycle end (``series/rig_state``, written with the cycle row, so a file cut by a
kill holds the state of exactly its last completed cycle). The wire itself is cold after a crash: the
resumed run starts it at room temperature.

With the end-of-test rule on, the resumed run goes on from the whole trial's history (``stop_history``): every
earlier piece's per-cycle F_max, each cycle once (a piece owns the cycles up to the next piece's offset, as the
report joins them), numbered by the trial, so the rule's minimum and its last checks count the trial's cycles.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..analysis.stopping import StopHistory, StopRule
from ..control.listener import ForwardingListener, RunListener
from ..control.loop import RunResult
from ..core.clock import Clock
from ..core.model import ThermalModel
from ..rig.base import Rig
from ..rig.capabilities import SimulatedBundle
from ..store.catalog import continuation_of, session_info
from ..store.session import Session, SessionError, earlier_piece_paths, read_session
from .checkpoints import RIG_STATE_SERIES
from .early_stop import cycle_f_max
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

    def stop_rule(self) -> StopRule | None:
        """The end-of-test rule the trial ran with (``stop_rule`` attribute), so a resumed piece keeps it;
        None when it ran without one (or the stored rule is not one this smatui can use)."""
        doc = self.metadata.get("stop_rule")
        if not isinstance(doc, dict):
            return None
        try:
            return StopRule(**{k: v for k, v in doc.items() if k in StopRule.__dataclass_fields__})
        except (TypeError, ValueError):
            return None

    def extra_metadata(self) -> dict:
        return {"resumed_from": str(self.path), "cycle_offset": self.cycles_done}


def _last_piece(piece: Path, continued: dict[str, Path] | None) -> tuple[Path, str]:
    """The last piece of the chain of resumed pieces that starts at ``piece``, and its status."""
    seen = {piece.name}
    while (nxt := continuation_of(piece, continued)) is not None and nxt.name not in seen:
        seen.add(nxt.name)
        piece = nxt
    return piece, session_info(piece).status


def resume_point(
    path: str | Path, *, extend_to: int | None = None, continued: dict[str, Path] | None = None
) -> ResumePoint:
    """Read a session (a dead writer's file included) and say where its trial goes on.

    ``extend_to``: the trial's new total of cycles, to continue a trial past its planned end (a campaign whose
    decay had not settled); a completed session may then be continued too. A session that a resumed piece
    beside it already continues is refused: a second continuation would run its cycles twice, on a bundle
    whose state is no longer the one saved there (``continued``: ``store.catalog.continued_pieces`` of the
    folder, when the caller has it)."""
    path = Path(path)
    try:
        session = read_session(path)  # opens with SWMR: the only way a killed writer's file opens
    except SessionError as exc:
        raise TrialError(f"cannot resume from {path}: {exc}") from None
    later = continuation_of(path, continued)
    if later is not None:
        last, status = _last_piece(later, continued)
        then = (
            f"its trial went on there and completed ({last.name}): nothing to resume"
            if status == "completed"
            else f"resume the trial from its last piece instead: smatui run --resume {last}"
        )
        raise TrialError(f"{path.name} was already resumed in {later.name}; {then}")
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


def resumed_event_message(point: ResumePoint, history: StopHistory | None = None) -> str:
    text = f"resumed from {point.path.name} after cycle {point.cycles_done} of {point.spec.cycles}"
    return f"{text}; {history.note}" if history is not None and history.note else text


def _earlier_piece(parent: str, child: Path) -> Path | None:
    """The file ``resumed_from`` names: as written, else by its name beside the child (a folder moved)."""
    for candidate in earlier_piece_paths(child, parent):
        if candidate.is_file():
            return candidate
    return None


def stop_history(point: ResumePoint) -> StopHistory:
    """The trial's cycles before ``point``, for the end-of-test rule: each earlier piece's per-cycle F_max by the
    early-stop wrapper's rule, each cycle once (a piece owns its cycles up to the next piece's ``cycle_offset``;
    the dead piece up to ``point.cycles_done``), numbered by the trial. An earlier piece that cannot be found or
    read ends the walk: the history then starts after it, and its note says so."""
    pieces: list[tuple[int, Path, Session]] = []  # (cycle_offset, path, session), newest first
    missing = ""
    path: Path | None = point.path
    seen: set[Path] = set()
    while path is not None and path.resolve() not in seen:
        seen.add(path.resolve())
        try:
            session = read_session(path)
        except SessionError as exc:
            missing = f"{path.name} cannot be read ({exc})"
            break
        offset = int(session.meta("cycle_offset", 0) or 0)
        if pieces and offset >= pieces[-1][0]:
            missing = f"{path.name} does not come before {pieces[-1][1].name} (cycle_offset {offset})"
            break
        pieces.append((offset, path, session))
        parent = session.meta("resumed_from")
        if not parent or offset == 0:
            break
        path = _earlier_piece(str(parent), path)
        if path is None:
            missing = f"{Path(str(parent)).name} was not found"
    cycles: list[int] = []
    f_max: list[float] = []
    end = point.cycles_done
    for offset, _, session in pieces:  # newest first; each piece owns (offset, end]
        s = session.samples
        local = np.asarray(s["cycle"], dtype=np.int64)
        keep = (local >= 1) & (local <= end - offset)
        ch = int(session.meta("channel", 0) or 0)
        temps = s["temp_c"] if s["temp_c"].ndim == 1 else s["temp_c"][:, ch]
        by_cycle = cycle_f_max(
            s["t_s"][keep],
            temps[keep],
            s["force_n"][keep],
            local[keep],
            s["phase"][keep],
            controller=str(session.meta("controller")),
            t_set_c=float(session.meta("t_set_c")),
        )
        got = sorted(by_cycle)
        cycles[:0] = [offset + c for c in got]
        f_max[:0] = [by_cycle[c] for c in got]
        end = offset
    names = ", ".join(p.name for _, p, _ in reversed(pieces))
    if end == 0:
        note = f"the end-of-test rule goes on from the trial's {point.cycles_done} earlier cycles ({names})"
    else:
        note = (
            f"the end-of-test rule goes on from the trial's cycles {end + 1}-{point.cycles_done} ({names}): "
            f"the piece before, {missing}, so its cycles 1-{end} are not in the rule's fit"
        )
    return StopHistory(point.cycles_done, tuple(cycles), tuple(f_max), note)


class _ResumedListener(ForwardingListener):
    """Writes the ``resumed`` event before the run's own ``start``."""

    def __init__(self, point: ResumePoint, inner: RunListener | None, history: StopHistory | None = None) -> None:
        super().__init__(inner)
        self.point = point
        self.history = history

    def on_loop(self, loop) -> None:
        loop.writer.event(0.0, "resumed", resumed_event_message(self.point, self.history))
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
    """Run the rest of ``point``'s trial into a new session linked to it (options as for ``run_trial``).

    With ``options.stop_rule`` the rule goes on from the whole trial's cycles (``stop_history``), read before
    anything is heated."""
    opt = replace(options) if options is not None else TrialOptions()
    if opt.stop_rule is not None and opt.stop_history is None:
        opt.stop_history = stop_history(point)
    if point.sim_state and isinstance(rig, SimulatedBundle):
        rig.restore_bundle_state(point.sim_state)
    opt.extra_metadata = {**(opt.extra_metadata or {}), **point.extra_metadata()}
    return run_trial(
        point.resumed_spec(),
        rig,
        clock,
        model,
        session_path,
        options=opt,
        listener=_ResumedListener(point, listener, opt.stop_history),
    )
