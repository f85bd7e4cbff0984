"""Help names the keys the screens really bind; the home table says what was checked (issue 13.12)."""

from __future__ import annotations

from smatui.tui.screens.help import help_text
from smatui.tui.screens.home import checks_cell, checks_sentence


def test_help_names_the_report_and_fatigue_keys_that_exist():
    text = help_text()
    assert "`ctrl+r` analyses" in text and "`ctrl+e` exports" in text
    assert "`enter` analyses" not in text and "`e` exports" not in text
    assert "`ctrl+s` starts" in text and "`s` starts" not in text


def test_checks_cell_counts_each_item_once_by_its_latest_outcome():
    checks = [{"step": f"manual {i}", "ok": True} for i in range(7)]
    checks += [{"step": "heat pulse ch0", "ok": False}, {"step": "heat pulse ch0", "ok": True}]
    assert checks_cell(checks) == "passed"
    assert "all 8 items passed" in checks_sentence(checks)
    checks.append({"step": "load cell", "ok": False})
    assert checks_cell(checks) == "1 failed"
    assert "failing: load cell" in checks_sentence(checks)
    assert checks_cell([]) == "-" and checks_sentence([]) == ""
