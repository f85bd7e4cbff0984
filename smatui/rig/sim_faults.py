"""The faults the simulated rig can be made to have (``SimulatedRig.inject``), the same set the emulator has where
a simulation can mean it:

- ``open_tc`` / ``tc_open``: open thermocouple (NaN, TC_OPEN, that wire's heater off as the firmware does);
- ``detached_tc``: the junction came off the wire: room temperature plus noise, no status bit;
- ``stuck``: the reading repeats;
- ``i2c_stuck``: the bus hangs: every wire SENSOR_MISSING and off for ``duration_s`` (the board clocks it free);
- ``load_cell_stuck``: the HX711 data line is stuck: force NaN, FORCE_STUCK;
- ``force_saturation``, ``lost_link``;
- ``weak_supply``: every wire gets ``scale`` of its heating power (a sagging supply, a bad connector);
- ``tc_swapped``: the thermocouples of ``channel`` and ``other`` (default the next channel) sit on each other's wire;
- ``tc_reversed``: the thermocouple's leads are reversed: it reads 2 * room - wire, falling as the wire heats;
- ``board_reset``: every heater off, RESET_SEEN, and LinkLost on every call until ``reconnect()``;
- ``mosfet_stuck``: full power whatever the duty, until the board latches UNCOMMANDED_HEAT and cuts the supply
  (protocol v3: every wire off, SUPPLY_OFF) until ``clear_faults(release_temperature_latches=True)``, cooled.

"""

from __future__ import annotations

from dataclasses import dataclass

FAULT_KINDS = (
    "open_tc",
    "tc_open",
    "detached_tc",
    "stuck",
    "i2c_stuck",
    "load_cell_stuck",
    "force_saturation",
    "lost_link",
    "board_reset",
    "mosfet_stuck",
    "weak_supply",
    "tc_swapped",
    "tc_reversed",
)


@dataclass(frozen=True)
class Fault:
    kind: str
    channel: int = 0
    at_s: float = 0.0  # rig time at which the fault starts
    duration_s: float | None = None  # None: until removed
    scale: float = 1.0  # weak_supply: the share of the heating power left
    other: int | None = None  # tc_swapped: the channel whose thermocouple changes place (None: the next one)

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault '{self.kind}': use one of {', '.join(FAULT_KINDS)}")
        if not 0.0 <= self.scale <= 1.0:
            raise ValueError(f"fault scale {self.scale} is outside 0..1")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"fault duration {self.duration_s} s must be positive (or None for until removed)")
