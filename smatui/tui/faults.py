"""A run's fault, worded for the rig in use: the simulated board has no USB cable to check.

The loop's fault records (core.faults.FaultRecord) carry what happened and what to do, written for the
real board. On the
simulated rig the same kinds have other causes (the host falling behind the simulation, an injected
fault), so the title and the advice are replaced there.
"""

from __future__ import annotations

TITLES = {
    "sensor_fault": "Thermocouple fault",
    "overtemp": "Over-temperature",
    "sensor_stuck": "Frozen temperature reading",
    "force_fault": "Load cell saturated",
    "lost_link": "Link to the rig lost",
    "heat_timeout": "Setpoint never reached",
    "cool_timeout": "Wire did not cool down",
    "firmware_cutoff": "The board switched a heater off",
    "watchdog": "The board's link watchdog tripped",
    "stale_data": "No fresh data from the rig",
}

# kind -> (title, what to do) on the simulated rig
SIM_WORDING = {
    "watchdog": (
        "The simulated board's watchdog tripped",
        "the host fell behind the simulation: run at a lower --speed (or max, which never falls behind), "
        "or close other busy programs",
    ),
    "stale_data": (
        "No fresh data from the simulated rig",
        "the host fell behind the simulation: run at a lower --speed or close other busy programs",
    ),
    "lost_link": (
        "The simulated link was cut",
        "a lost-link fault was injected into the simulated rig: restart without it",
    ),
    "firmware_cutoff": (
        "The simulated board switched a heater off",
        "the simulated wire passed the board's cut-off: check the model used, then start again",
    ),
}


def word_fault(kind: str, what: str, todo: str, backend: str) -> tuple[str, str, str]:
    """(title, what happened, what to do) for a fault of ``kind`` on a rig whose backend is ``backend``."""
    title = TITLES.get(kind, "Run stopped by a fault")
    if backend == "sim" and kind in SIM_WORDING:
        title, todo = SIM_WORDING[kind]
    return title, what, todo
