"""Stop a running fatigue trial once F_inf has settled (``analysis.stopping``), as a normal completed run.

The stop happens at a cycle end without touching the loop: the trial's generator is wrapped, and when the
wrapped generator reports a finished cycle the rule is asked first; if it is met, the wrapper answers as a
generator does after its last cycle (heaters off, run ``completed``). The rule sees each cycle's maximum force
by the report's own rule (paper window, outliers removed, ``analysis.cycles``) from the samples the loop hands
to ``on_step``, so the decision and the report agree.

A resumed piece (``procedures.resume``) passes the trial's earlier cycles as a ``StopHistory``: the rule goes
on from them and numbers this session's cycles by the trial (``cycle_offset + cycle``), so its minimum, its
last checks and the settled cycle are the whole trial's. The earlier pieces' maxima come from their samples
by the same rule (``cycle_f_max``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..analysis.stopping import Settled, SettleTracker, StopHistory, StopRule
from ..control.generators import GeneratorStep, InputGenerator
from ..control.listener import ForwardingListener, RunListener
from ..core.phases import Phase


@dataclass
class _CycleSamples:
    t_s: list
    temp_c: list
    force_n: list
    phase: list


def cycle_f_max(t_s, temp_c, force_n, cycle, phase, *, controller: str, t_set_c: float) -> dict[int, float]:
    """{cycle: F_max} by the report's rule (paper window, outliers removed); NaN where a cycle has no valid one."""
    from ..analysis.cycles import cycle_maxima  # scipy: loaded at the first cycle end, not at start-up

    res = cycle_maxima(t_s, temp_c, force_n, cycle, phase, controller=controller, t_set_c=t_set_c)
    return {r.cycle: float(r.f_max_n) if r.status == "ok" else float("nan") for r in res}


class EarlyStop(ForwardingListener):
    """Watches one trial as its listener (then passes everything on); ``wrap`` wraps the trial's generator.

    ``history``: a resumed piece's earlier cycles; this session's cycle v is then the trial's ``offset + v``.
    """

    def __init__(
        self,
        rule: StopRule,
        controller: str,
        t_set_c: float,
        channel: int = 0,
        inner: RunListener | None = None,
        history: StopHistory | None = None,
    ) -> None:
        super().__init__(inner)
        self.tracker = SettleTracker(rule)
        self.cycle_offset = 0
        if history is not None:
            self.tracker.prime(history.cycles, history.f_max_n)
            self.cycle_offset = int(history.cycle_offset)
        self.controller = controller
        self.t_set_c = t_set_c
        self.channel = channel
        self._buf: dict[int, _CycleSamples] = {}
        self.on_settled: Callable[[float, Settled], None] | None = None  # once, when the rule is met

    @property
    def settled(self) -> Settled | None:
        return self.tracker.settled

    def on_step(self, rec) -> None:
        buf = self._buf.get(rec.cycle)
        if buf is None:
            buf = self._buf[rec.cycle] = _CycleSamples([], [], [], [])
        buf.t_s.append(rec.t_s)
        buf.temp_c.append(rec.temps_c[self.channel])
        buf.force_n.append(rec.force_n)
        buf.phase.append(rec.phase)
        super().on_step(rec)

    def cycle_done(self, cycle: int) -> Settled | None:
        """Feed the finished cycle (this session's number) to the rule; the settled answer once it is met."""
        buf = self._buf.pop(cycle, None)
        f_max = float("nan")
        if buf is not None and buf.t_s:
            f_max = cycle_f_max(
                buf.t_s,
                buf.temp_c,
                buf.force_n,
                [cycle] * len(buf.t_s),
                buf.phase,
                controller=self.controller,
                t_set_c=self.t_set_c,
            ).get(cycle, f_max)
        before = self.tracker.settled
        settled = self.tracker.add(self.cycle_offset + cycle, f_max)
        if settled is not None and before is None and self.on_settled is not None:
            self.on_settled(buf.t_s[-1] if buf is not None and buf.t_s else 0.0, settled)
        return settled

    def message(self, settled: Settled) -> str:
        """The ``settled`` event's text: the trial's cycles, and this session's share of them when resumed."""
        return settled.message(self.cycle_offset)

    def wrap(self, generator: InputGenerator) -> StoppableGenerator:
        return StoppableGenerator(generator, self)


class StoppableGenerator:
    """A generator that ends the run at the first cycle end where the stop rule is met."""

    def __init__(self, inner: InputGenerator, watcher: EarlyStop) -> None:
        self._inner = inner
        self._watcher = watcher

    @property
    def name(self) -> str:
        return self._inner.name

    def restart_cycle(self) -> None:
        self._inner.restart_cycle()

    def step(self, t_s: float, temp_c: float) -> GeneratorStep:
        step = self._inner.step(t_s, temp_c)
        if step.completed_cycle is not None and not step.done:
            if self._watcher.cycle_done(step.completed_cycle) is not None:
                return GeneratorStep(
                    0.0, step.completed_cycle, Phase.COOL, completed_cycle=step.completed_cycle, done=True
                )
        return step

    def __getattr__(self, name):  # to_dict, cycles_total, expected_cycle_s
        return getattr(self._inner, name)
