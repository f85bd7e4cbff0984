"""The plan files' TOML writer: what it writes reads back with tomllib to the same values."""

import math
import tomllib

import pytest

from smatui.store.toml_write import dumps


def test_round_trip_of_scalars_lists_and_tables():
    doc = {
        "name": 'odd "name" \\ with é and\nnewline',
        "n": 3,
        "x": 0.1,
        "big": 1e300,
        "neg": -2.5,
        "ok": True,
        "temps": [100.0, 117.5],
        "names": ["a", "b c"],
        "empty": [],
        "key with space": 1,
        "trial": [{"index": 1, "t_set_c": 140.0, "why": ""}, {"index": 2, "t_set_c": 160.0, "why": "bisect"}],
    }
    assert tomllib.loads(dumps(doc)) == doc


def test_none_is_left_out():
    assert tomllib.loads(dumps({"a": None, "b": 1})) == {"b": 1}


@pytest.mark.parametrize("bad", [{"x": math.nan}, {"x": math.inf}, {"t": {"nested": 1}}, {"o": object()}])
def test_values_toml_cannot_hold_are_refused(bad):
    with pytest.raises(ValueError):
        dumps(bad)
