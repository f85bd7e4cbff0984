"""Stop a running fatigue trial once F_inf has settled (``analysis.stopping``), as a normal completed run.

The stop happens at a cycle end without touching the loop: the trial's generator is wrapped, and when the
wrapped generator reports a finished cycle the rule is asked first; if it is met, the wrapper answers as a
generator does after its last cycle (heaters off, run ``completed``). The rule sees each cycle's maximum force
by the report's own rule (paper window, outliers removed, ``analysis.cycles``) from the samples the loop hands
to ``on_step``, so the decision and the report agree.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..analysis.stopping import Settled, SettleTracker, StopRule
from ..control.generators import GeneratorStep
from ..control.listener import ForwardingListener, RunListener
from ..core.phases import Phase


@dataclass
class _CycleSamples:
    t_s: list
    temp_c: list
    force_n: list
    phase: list


class EarlyStop(ForwardingListener):
    """Watches one trial as its listener (then passes everything on); ``wrap`` wraps the trial's generator."""

    def __init__(
        self, rule: StopRule, controller: str, t_set_c: float, channel: int = 0, inner: RunListener | None = None
    ) -> None:
        super().__init__(inner)
        self.tracker = SettleTracker(rule)
        self.controller = controller
        self.t_set_c = t_set_c
        self.channel = channel
        self._buf: dict[int, _CycleSamples] = {}
        self.on_settled = None  # called once with (t_s, Settled) when the rule is met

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
        """Feed the finished cycle's maximum force to the rule; the settled answer once the rule is met."""
        from ..analysis.cycles import cycle_maxima  # scipy: loaded at the first cycle end, not at start-up

        buf = self._buf.pop(cycle, None)
        f_max = float("nan")
        if buf is not None and buf.t_s:
            res = cycle_maxima(
                buf.t_s,
                buf.temp_c,
                buf.force_n,
                [cycle] * len(buf.t_s),
                buf.phase,
                controller=self.controller,
                t_set_c=self.t_set_c,
            )
            if res and res[0].status == "ok":
                f_max = float(res[0].f_max_n)
        before = self.tracker.settled
        settled = self.tracker.add(cycle, f_max)
        if settled is not None and before is None and self.on_settled is not None:
            self.on_settled(buf.t_s[-1] if buf is not None and buf.t_s else 0.0, settled)
        return settled

    def wrap(self, generator) -> StoppableGenerator:
        return StoppableGenerator(generator, self)


class StoppableGenerator:
    """A generator that ends the run at the first cycle end where the stop rule is met."""

    def __init__(self, inner, watcher: EarlyStop) -> None:
        self._inner = inner
        self._watcher = watcher

    def step(self, t_s: float, temp_c: float) -> GeneratorStep:
        step = self._inner.step(t_s, temp_c)
        if step.completed_cycle is not None and not step.done:
            if self._watcher.cycle_done(step.completed_cycle) is not None:
                return GeneratorStep(
                    0.0, step.completed_cycle, Phase.COOL, completed_cycle=step.completed_cycle, done=True
                )
        return step

    def __getattr__(self, name):  # name, to_dict, cycles_total, expected_cycle_s, restart_cycle
        return getattr(self._inner, name)
