"""Interlocks before heating: a real rig heats only a bundle whose hot-swap checks passed.

On the serial rig (a real board, a real wire) a fatigue run, a calibration or a lift is refused for a bundle
whose checks have not passed, unless the technician overrides it; the override (who and why) is recorded in
the session. A fault drill heats too, but the safe drills are themselves the checklist's last step on the
board: a drill needs the rig checks before them (``drill_checks_state``: none failed, the heat pulse on its
wire passed), under the same rule. On the simulated and emulated rigs nothing can burn, so the same finding is
only a warning. Both front ends call ``heating_interlock`` and show its one-line answer; neither decides for
itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.errors import SmatuiError

#: Rigs on which a failed interlock refuses the run (elsewhere it warns).
ENFORCING_RIGS = ("serial",)


class InterlockError(SmatuiError):
    """Heating refused: the message says why and how to proceed."""


@dataclass(frozen=True)
class Override:
    who: str
    why: str

    def to_dict(self) -> dict:
        return {"who": self.who, "why": self.why}


def parse_override(text: str) -> Override:
    """'NAME: REASON' (both parts required) -> Override."""
    who, sep, why = (text or "").partition(":")
    who, why = who.strip(), why.strip()
    if not sep or not who or not why:
        raise InterlockError("an override needs who and why, as 'NAME: REASON' (e.g. 'J. Smith: checks done by hand')")
    if len(who) > 64 or len(why) > 200:
        raise InterlockError("an override's name is at most 64 characters and its reason at most 200")
    return Override(who, why)


def checks_state(record, bundle_id: str = "") -> tuple[bool, str]:
    """(passed, what is missing) for a registry record (None: the bundle is not registered)."""
    if record is None:
        return False, f"bundle {bundle_id or '?'} is not registered, so it has no hot-swap checks"
    if record.state == "registered":
        return False, f"bundle {record.id}'s hot-swap checks have not all passed yet"
    latest: dict[str, dict] = {}
    for check in record.checks:
        latest[check.get("step", "?")] = check  # the newest outcome of each step counts
    failed = [step for step, check in latest.items() if not check.get("ok", False)]
    if failed:
        return False, f"bundle {record.id}'s latest checks failed: {', '.join(sorted(failed))}"
    return True, ""


def drill_checks_state(record, bundle_id: str = "", channel: int = 0) -> tuple[bool, str]:
    """(passed, what is missing) for a fault drill on ``channel``: every check passed, or at least the rig checks
    the checklist runs before its drills (none failed, the heat pulse on that wire passed); a drill that failed
    before may be run again."""
    passed, missing = checks_state(record, bundle_id)
    if passed or record is None:
        return passed, missing
    latest: dict[str, dict] = {}
    for check in record.checks:
        step = check.get("step", "?")
        if not step.startswith("drill "):
            latest[step] = check
    failed = [step for step, check in latest.items() if not check.get("ok", False)]
    if failed:
        return False, f"bundle {record.id}'s latest checks failed: {', '.join(sorted(failed))}"
    if not latest.get(f"heat pulse ch{channel}", {}).get("ok", False):
        return False, f"bundle {record.id}'s heat pulse on ch{channel} has not passed yet (the step before the drills)"
    return True, ""


def heating_interlock(
    record,
    bundle_id: str,
    rig_kind: str,
    what: str,
    override: Override | None = None,
    checks: tuple[bool, str] | None = None,
) -> tuple[str | None, dict | None]:
    """Decide whether ``what`` ('a fatigue run', 'a calibration', 'the lift', 'a drill') may heat bundle
    ``bundle_id``; ``checks`` is the (passed, missing) that applies (default ``checks_state``).

    Returns (warning or None, the override record to store in the session or None). Raises InterlockError
    when the rig is real, the checks have not passed and there is no override.
    """
    passed, missing = checks if checks is not None else checks_state(record, bundle_id)
    if passed:
        return None, None
    if rig_kind not in ENFORCING_RIGS:
        return f"{missing}; on the real rig {what} would be refused until they pass", None
    if override is None:
        raise InterlockError(
            f"{what} on the real rig is refused: {missing}. Run the hot-swap checklist in the TUI, "
            "or override with --override 'NAME: REASON' (recorded in the session)"
        )
    return (
        f"{missing}; overridden by {override.who} ({override.why})",
        {"interlock": "hot-swap checks", "missing": missing, **override.to_dict()},
    )


def heating_summary(
    *,
    bundle: str,
    controller: str,
    t_set_c: float,
    cycles: int,
    expected_s: float | None,
    model_source: str,
    rig_kind: str,
) -> str:
    """The one paragraph confirmed before heating starts (TUI) or printed before it starts (CLI)."""
    if expected_s is None or expected_s != expected_s:
        duration = "unknown"
    else:
        minutes, seconds = divmod(int(round(expected_s)), 60)
        hours, minutes = divmod(minutes, 60)
        duration = f"{hours}:{minutes:02d}:{seconds:02d}" if hours else f"{minutes}:{seconds:02d}"
    return (
        f"bundle {bundle}, generator {controller}, T_SET {t_set_c:g} degC, {cycles} cycles, about {duration} "
        f"on the {rig_kind} rig, model {model_source}"
    )
