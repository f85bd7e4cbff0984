"""The loop builds a StepRecord each period only for a listener that does something with it."""

from smatui.control.listener import ForwardingListener, RunListener


class _Steps(RunListener):
    def on_step(self, record) -> None:
        pass


class _OwnSteps(ForwardingListener):
    def on_step(self, record) -> None:
        super().on_step(record)


def test_wants_steps_follows_who_handles_on_step():
    assert not RunListener().wants_steps()
    assert _Steps().wants_steps()
    assert not ForwardingListener().wants_steps()
    assert not ForwardingListener(ForwardingListener(RunListener())).wants_steps()
    assert ForwardingListener(ForwardingListener(_Steps())).wants_steps()
    assert _OwnSteps(RunListener()).wants_steps()
