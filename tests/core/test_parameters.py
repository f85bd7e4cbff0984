"""The table of user-facing numbers (core.limits): each default lies in its range, typed text is ASCII digits only."""

from __future__ import annotations

import pytest

from smatui.core import limits
from smatui.core.limits import LIMITS, Limit, LimitError, Parameter, check, parse


def test_limit_is_the_parameter_class():
    assert Limit is Parameter


@pytest.mark.parametrize("p", list(LIMITS.values()), ids=list(LIMITS))
def test_every_default_lies_in_its_range(p):
    if p.default is None:
        return
    assert check(p.name, p.default) == p.default
    assert isinstance(p.default, int) if p.integer else isinstance(p.default, float)
    assert parse(p.name, p.default_text()) == p.default  # the text a form shows reads back as the default


def test_numbers_a_user_types_have_a_help_phrase():
    for name in ("t_set_c", "hard_limit_c", "temp_limit_c", "cycles", "lift_cycles", "minutes", "duty_max"):
        assert LIMITS[name].help and "%" not in LIMITS[name].help  # argparse %-formats help


@pytest.mark.parametrize("typed", ["²", "٣", "１٠٠", "1²", "١٤٠"])
@pytest.mark.parametrize("name", ["cycles", "t_set_c", "seed"])
def test_parse_takes_ascii_digits_only(name, typed):
    with pytest.raises(LimitError, match="digits 0-9") as err:
        parse(name, typed, "Cycles")
    assert "\n" not in str(err.value)
    with pytest.raises(LimitError, match="digits 0-9"):
        check(name, typed, "Cycles")


def test_parse_still_reads_what_it_read():
    assert parse("cycles", " 100 ") == 100 and parse("cycles", "1e2") == 100
    assert parse("t_set_c", "140.5") == 140.5 and parse("seed", "+3") == 3


def test_the_readme_table_has_the_defaults():
    assert "| `cycles` |  | 1 to 100000 | 100 |" in limits.table_markdown()
