"""A real rig heats only a checked bundle, unless someone overrides it and says why."""

import pytest

from smatui.procedures.interlocks import (
    InterlockError,
    Override,
    checks_state,
    heating_interlock,
    heating_summary,
    parse_override,
)
from smatui.store.bundles import BundleRecord


def _rec(state="checked", checks=()):
    return BundleRecord(id="B01", state=state, checks=list(checks))


def test_checked_bundle_heats_on_every_rig():
    for rig in ("sim", "emulated", "serial"):
        assert heating_interlock(_rec(), "B01", rig, "a fatigue run") == (None, None)


@pytest.mark.parametrize(
    "record",
    [
        None,
        _rec("registered"),
        _rec(checks=[{"step": "load cell", "ok": True}, {"step": "heat pulse ch0", "ok": False}]),
    ],
)
def test_unchecked_bundle_is_refused_on_the_real_rig_and_warned_about_in_simulation(record):
    with pytest.raises(InterlockError, match="refused.*--override"):
        heating_interlock(record, "B01", "serial", "a fatigue run")
    warning, stored = heating_interlock(record, "B01", "sim", "a fatigue run")
    assert "would be refused" in warning and stored is None


def test_a_later_passing_check_replaces_an_earlier_failure():
    rec = _rec(checks=[{"step": "heat pulse ch0", "ok": False}, {"step": "heat pulse ch0", "ok": True}])
    assert checks_state(rec) == (True, "")


def test_override_is_recorded_with_who_and_why():
    warning, stored = heating_interlock(
        _rec("registered"), "B01", "serial", "the lift", Override("Ana", "checked by hand")
    )
    assert "overridden by Ana" in warning
    assert stored["who"] == "Ana" and stored["why"] == "checked by hand" and "missing" in stored


@pytest.mark.parametrize("text", ["", "Ana", "Ana:", ": because", "x" * 65 + ": why"])
def test_an_override_needs_a_name_and_a_reason(text):
    with pytest.raises(InterlockError):
        parse_override(text)
    assert parse_override("Ana Lima: thermocouples checked with a meter") == Override(
        "Ana Lima", "thermocouples checked with a meter"
    )


def test_summary_names_everything_that_shapes_the_run():
    s = heating_summary(
        bundle="B01",
        controller="C1",
        t_set_c=140.0,
        cycles=100,
        expected_s=6720.0,
        model_source="bundle:B01",
        rig_kind="serial",
    )
    assert (
        s == "bundle B01, generator C1, T_SET 140 degC, 100 cycles, about 1:52:00 on the serial rig, model bundle:B01"
    )


def _check(step, ok=True):
    return {"step": step, "ok": ok, "detail": "", "what_to_do": "", "data": {}, "at": "2025-03-14T09:00:00"}


def test_a_drill_needs_the_rig_checks_before_the_drills_and_may_be_run_again_after_failing():
    from smatui.procedures.interlocks import drill_checks_state

    before = [_check("thermocouple ch0"), _check("load cell"), _check("heat pulse ch0")]
    assert drill_checks_state(_rec("registered", before), "B01") == (True, "")  # mid-checklist: the drills' turn
    again = before + [_check("drill stalled-loop", ok=False)]
    assert drill_checks_state(_rec("registered", again), "B01") == (True, "")  # a failed drill is run again
    passed, missing = drill_checks_state(_rec("registered", before[:2]), "B01")
    assert not passed and "heat pulse on ch0 has not passed" in missing
    passed, missing = drill_checks_state(_rec("registered", before), "B01", channel=1)
    assert not passed and "ch1" in missing
    passed, missing = drill_checks_state(_rec("registered", [*before, _check("load cell", ok=False)]), "B01")
    assert not passed and "latest checks failed: load cell" in missing
    assert not drill_checks_state(None, "B09")[0]
    assert drill_checks_state(_rec("checked"), "B01") == (True, "")
    with pytest.raises(InterlockError, match="a drill on the real rig is refused"):
        heating_interlock(
            _rec("registered"), "B01", "serial", "a drill", checks=drill_checks_state(_rec("registered"), "B01")
        )
