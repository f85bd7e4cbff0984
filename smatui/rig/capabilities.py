"""Optional rig features as small protocols: ask ``isinstance(rig, HasLinkStats)``, never probe attributes.

``rig.base.Rig`` is what every backend does; these say what only some do. They are runtime-checkable,
so a backend need not inherit from them: having the methods is enough (structural typing).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from ..core.model import ThermalModel


@runtime_checkable
class HasNominalModel(Protocol):
    """A rig that knows a thermal model of its wires before any calibration (the simulated rig)."""

    def nominal_model(self, channel: int = 0) -> ThermalModel: ...


@runtime_checkable
class SimulatedBundle(Protocol):
    """A rig whose wires are a simulated bundle: swap one in and carry its fatigue from session to session."""

    def swap_bundle(self, bundle_key: str, state: list[dict] | None = None) -> None: ...

    def export_bundle_state(self) -> list[dict]: ...

    def restore_bundle_state(self, state: list[dict]) -> None: ...


@runtime_checkable
class ClearsFaults(Protocol):
    """A rig with a latched fault (the link watchdog) that the host can clear, as the board's CLEAR_FAULT.

    ``release_temperature_latches`` also releases the over-temperature and uncommanded-heat latches of wires that
    have cooled; only an operator's acknowledgement may ask for it.
    """

    def clear_faults(self, release_temperature_latches: bool = False) -> None: ...


@runtime_checkable
class HasLinkStats(Protocol):
    """A rig behind a link that counts what crossed it (frames, CRC errors, round trips)."""

    def link_stats(self) -> dict: ...


@runtime_checkable
class ReportsAppliedDuties(Protocol):
    """A rig that can say what its heaters actually do (after its watchdog), not only what was asked."""

    @property
    def applied_duties(self) -> tuple[float, ...]: ...


@runtime_checkable
class HasSimulatedTip(Protocol):
    """A rig with a simulated limb tip that a synthetic camera can film, and a lift load to hang on it."""

    lift: object  # rig.plant.LiftLoad, or None in the blocked-force test

    def tip_mm(self) -> tuple[float, float]: ...


@runtime_checkable
class Reconnects(Protocol):
    """A rig that can open its link again after it was lost (the serial board; the simulated one after an
    injected board reset)."""

    def reconnect(self) -> None: ...


@runtime_checkable
class HasTrueTemperature(Protocol):
    """A rig that knows its wires' real temperature whatever the thermocouples say (the simulated plant, the
    emulator's model): what a fault drill reports as the true peak."""

    def true_temp_c(self, channel: int) -> float: ...


@runtime_checkable
class Tares(Protocol):
    """A rig whose load-cell zero the host can set from fresh readings with the limb unloaded
    (``procedures/tare.py``). Returns the stored tare: raw HX711 counts (an int) on the board, which keeps it in
    its EEPROM (SET_CONFIG tare) for every later run; newtons (a float) on the simulated rig, which keeps it
    for the life of the rig object (the TUI's session; a new process starts untared)."""

    def tare(self, n_samples: int = 32, timeout_s: float | None = None) -> int | float: ...


def applied_duties(rig) -> tuple[float, ...] | None:
    """The heaters' actual duties when the rig can say, else None (the screens show "heaters off" then)."""
    return tuple(rig.applied_duties) if isinstance(rig, ReportsAppliedDuties) else None
