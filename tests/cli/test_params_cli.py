"""Every number flag of the command line is a parameter of core.limits (type, default and help from the table)."""

from __future__ import annotations

import argparse

import pytest

from smatui.cli import build_parser, main
from smatui.core.limits import LIMITS


def _options(parser: argparse.ArgumentParser, prog: str = "smatui"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, f"{prog} {name}")
        elif action.option_strings:
            yield prog, action


def _typed():
    return [(prog, a) for prog, a in _options(build_parser()) if a.type is not None]


def test_the_walk_finds_the_number_flags():
    flags = {(prog, a.option_strings[0]) for prog, a in _typed()}
    assert {("smatui run", "--t-set"), ("smatui drill", "--seed"), ("smatui track", "--quad-decimate")} <= flags
    assert len(flags) >= 30


@pytest.mark.parametrize("prog,action", _typed(), ids=lambda x: x if isinstance(x, str) else x.option_strings[0])
def test_every_number_flag_comes_from_the_table(prog, action):
    name = getattr(action.type, "parameter", None)
    assert name in LIMITS, f"{prog} {action.option_strings[0]}: type={action.type!r}, use common.add_param"
    param = LIMITS[name]
    assert param.describe() in action.help, f"{prog} {action.option_strings[0]}: help without the table's range"
    if action.default is not None and action.default != "max":
        assert action.type(param.format_value(action.default)) == action.default  # the default is in range


@pytest.mark.parametrize(
    "argv",
    [
        ["drill", "--fault", "stalled-loop", "--t-set", "١٤٠"],
        ["run", "--controller", "C1", "--t-set", "140", "--bundle", "B01", "--cycles", "٣"],
        ["demo", "--seed", "²"],
        ["track", "x.avi", "--tag-size-mm", "٢٠"],
    ],
)
def test_a_non_ascii_number_is_refused_in_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "digits 0-9" in err and len(err.strip().splitlines()) == 1


def test_flags_that_took_int_or_float_keep_their_defaults():
    drill = build_parser().parse_args(["drill", "--fault", "stalled-loop"])
    assert (drill.t_set, drill.channel, drill.seed) == (140.0, 0, 0)
    track = build_parser().parse_args(["track", "v.avi", "--tag-size-mm", "25"])
    assert track.tag_id is None and track.quad_decimate == 2.0 and track.tag_size_mm == 25.0
    cal = build_parser().parse_args(["camera-calib", "a.png", "--board", "9x6", "--square-mm", "20", "--out", "c"])
    assert cal.every == 10 and cal.square_mm == 20.0
    camp = build_parser().parse_args(["campaign", "run", "c1"])
    assert camp.workers == 2 and camp.speed is None
