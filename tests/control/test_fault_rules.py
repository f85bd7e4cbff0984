"""The loop's fault rules (control/fault_rules.py): one named check per rule, applied in a fixed order, and the
generator asked through its protocol."""

import ast
import math
import re
from pathlib import Path

import smatui
from smatui.control import fault_rules
from smatui.control.fault_rules import (
    FaultRule,
    ForceLost,
    ForceSaturated,
    OverTemperature,
    PeriodFacts,
    SensorFault,
    StaleTelemetry,
    UncommandedHeat,
    period_rules,
)
from smatui.control.generators import InputGenerator, RandomPWMGenerator, make_generator
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import VirtualClock
from smatui.procedures.early_stop import StoppableGenerator
from smatui.rig.base import ChannelStatus, RigStatus, Sample
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig

CONTROL = Path(smatui.__file__).resolve().parent / "control"  # a compiled module's __file__ is the extension's
# Docstrings from the source: the compiled hot path keeps none.
RULES_TREE = ast.parse((CONTROL / "fault_rules.py").read_text())


def _sample(temp: float = 80.0, channel_bits: int = 0, status: int = 0, force: float = 1.0) -> Sample:
    return Sample(0.0, (temp, 25.0), force, (channel_bits, 0), status, 0)


def _facts(sample: Sample, t: float = 1.0, k: int = 5, last_u: float = 0.5) -> PeriodFacts:
    facts = PeriodFacts(0, 0.2)
    facts.observe(sample, t, sample.temps_c[0], k, last_u)
    return facts


def test_the_loop_applies_the_rules_in_their_documented_order():
    rules = period_rules(
        stale_after_s=1.0,
        response=None,
        overtemp_limit_c=155.0,
        stuck_after_s=10.0,
        force_saturated_after_s=1.0,
        warn=lambda t, kind, message: None,
        force_lost_after_s=1.0,
        n_wires=2,
    )
    names = [type(r).__name__ for r in rules]
    assert names == [
        "SensorFault",
        "UncommandedHeat",
        "FirmwareCutoff",
        "BoardWatchdog",
        "StaleTelemetry",
        "OverTemperature",
        "FrozenReading",
        "ForceSaturated",
        "ForceLost",
    ]
    # The module's table lists every rule, in the same order (ReadingIgnoresHeat, NoRiseUnderHeat and LoopStalled
    # where they apply).
    doc = ast.get_docstring(RULES_TREE)
    table = [line.split()[0] for line in doc.splitlines() if re.match(r"^    [A-Z]\w+\s{2,}", line)]
    assert [n for n in table if n not in ("ReadingIgnoresHeat", "NoRiseUnderHeat", "LoopStalled")] == names
    loop = ControlLoop(
        SimulatedRig(VirtualClock()),
        VirtualClock(),
        make_generator("C2", 140.0, 1),
        Supervisor(SIM_NOMINAL_MODEL, 140.0),
        LoopConfig(t_set_c=140.0, force_required=False),
    )
    assert [type(r).__name__ for r in loop._rules] == [*names[:5], "ReadingIgnoresHeat", *names[5:-1]]


def test_every_rule_says_its_rule_and_the_fault_it_raises():
    rules = [c.__name__ for c in vars(fault_rules).values() if isinstance(c, type) and issubclass(c, FaultRule)]
    assert len(rules) == 13  # the base and twelve rules
    docs = {node.name: ast.get_docstring(node) for node in RULES_TREE.body if isinstance(node, ast.ClassDef)}
    for rule in rules:
        if rule != "FaultRule":
            assert docs[rule] and re.search(r"``[a-z_]+``", docs[rule]), rule


def test_the_first_rule_that_holds_is_the_fault():
    hot_and_open = _sample(temp=math.nan, channel_bits=int(ChannelStatus.TC_OPEN))
    assert SensorFault().check(_facts(hot_and_open), hot_and_open).kind == "sensor_fault"
    clean = _sample()
    assert all(r.check(_facts(clean), clean) is None for r in (SensorFault(), OverTemperature(155.0)))
    hot = _sample(temp=160.0)
    assert OverTemperature(155.0).check(_facts(hot), hot).text.startswith("channel 0 at 160.0 degC, above the 155")


def test_rules_that_wait_fault_only_after_their_time():
    stale = _sample(status=int(RigStatus.STALE))
    rule = StaleTelemetry(1.0)
    assert rule.check(_facts(stale, t=2.0), stale) is None
    assert rule.check(_facts(stale, t=2.8), stale) is None
    assert rule.check(_facts(_sample(), t=3.0), _sample()) is None  # fresh again: the wait starts over
    assert rule.check(_facts(stale, t=3.2), stale) is None
    assert rule.check(_facts(stale, t=4.2), stale).kind == "stale_data"

    heard = []
    saturated = _sample(status=int(RigStatus.FORCE_SATURATED))
    rule = ForceSaturated(1.0, lambda t, kind, message: heard.append((t, kind)))
    assert rule.check(_facts(saturated, t=1.0), saturated) is None and heard == [(1.0, "force_saturated")]
    assert rule.check(_facts(saturated, t=2.0), saturated).kind == "force_fault" and len(heard) == 1

    no_force = _sample(force=math.nan)
    rule = ForceLost(1.0)
    assert rule.check(_facts(no_force, t=1.0), no_force) is None
    assert "not answering" in rule.check(_facts(no_force, t=2.0), no_force).text


def test_generators_are_asked_through_their_protocol_not_probed():
    gen = make_generator("C1", 140.0, 2)
    for g in (gen, make_generator("C2", 140.0, 2), RandomPWMGenerator(), StoppableGenerator(gen, None)):
        assert isinstance(g, InputGenerator), type(g).__name__
    assert StoppableGenerator(gen, None).name == "C1"
    assert not re.search(r"(getattr|hasattr)\([^,()]*generator", (CONTROL / "loop.py").read_text())


def test_uncommanded_heat_on_any_wire_from_the_board_or_the_watch():
    rule = UncommandedHeat(2, 0)
    latched = Sample(0.0, (80.0, 90.0), 1.0, (0, int(ChannelStatus.UNCOMMANDED_HEAT)), int(RigStatus.SUPPLY_OFF), 0)
    fault = rule.check(_facts(latched, k=1), latched)
    assert fault.kind == "uncommanded_heat" and "wire 2 reads 90.0 degC" in fault.text
    assert "cut the heater supply now" in fault.text
    cut = _sample(status=int(RigStatus.SUPPLY_OFF))
    assert rule.check(_facts(cut, k=1), cut) is None  # a cut from before the run
    assert rule.check(_facts(cut, k=5), cut).kind == "firmware_cutoff"
    tripped = _sample(status=int(RigStatus.SUPPLY_OFF | RigStatus.WATCHDOG_TRIPPED))
    assert rule.check(_facts(tripped, k=5), tripped) is None  # BoardWatchdog's to say
    watch = UncommandedHeat(2, 0)  # wire 2 (duty 0 all along) warms by itself after the settle time
    for k, temp in enumerate([25.0] * 30 + [31.0]):
        s = Sample(0.0, (80.0, temp), 1.0, (0, 0), 0, 0)
        fault = watch.check(_facts(s, t=0.2 * k, k=k + 1), s)
    assert fault.kind == "uncommanded_heat" and fault.text.startswith("wire 2 heating with duty 0")
