"""The Rig protocol: what every backend (simulated plant, serial board, emulated firmware) offers.

The control loop only ever talks to this interface, so the same code drives all three rigs.
A rig reads one sample of every channel (wire) and the load cell, sets PWM duties, and turns
every heater off. ``all_off`` must never raise: it is called on every way out of a run.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from ..core.errors import SmatuiError


class ChannelStatus(enum.IntFlag):
    """Per-wire status bits reported with each sample (same bit values as the firmware)."""

    OK = 0
    TC_OPEN = 0x01  # thermocouple open circuit
    TC_SHORT = 0x02  # thermocouple shorted to ground or supply
    SENSOR_MISSING = 0x04  # no MCP9600 answering for this wire
    STALE = 0x08  # temperature not updated for longer than expected
    OVERTEMP_CUTOFF = 0x10  # firmware hard cut-off has turned this wire off
    HEATER_DISABLED = 0x20  # wire switched off by the firmware for any reason
    TC_RANGE = 0x40  # MCP9600 "input range": the thermocouple EMF is outside the type's range
    UNCOMMANDED_HEAT = 0x80  # the firmware saw this wire heat with its duty at 0 (a MOSFET stuck on): latched


class RigStatus(enum.IntFlag):
    """Rig-wide status bits reported with each sample (same bit values as the firmware)."""

    OK = 0
    FORCE_SATURATED = 0x01  # load-cell ADC at its rail
    FORCE_MISSING = 0x02  # load cell not ready / not answering
    WATCHDOG_TRIPPED = 0x04  # link watchdog switched every heater off
    STALE = 0x08  # no fresh telemetry (host side)
    RESET_SEEN = 0x10  # board rebooted since the last sample
    HEAT_EXPIRED = 0x20  # heaters were on and no duty command came in time (latched with WATCHDOG_TRIPPED)
    FORCE_STUCK = 0x40  # load cell's data line stuck low, or the same count again and again
    SUPPLY_OFF = 0x80  # the firmware's master-enable output is low: the heater supply is cut


#: Channel bits that mean the temperature cannot be trusted for control.
SENSOR_FAULT_BITS = (
    ChannelStatus.TC_OPEN
    | ChannelStatus.TC_SHORT
    | ChannelStatus.TC_RANGE
    | ChannelStatus.SENSOR_MISSING
    | ChannelStatus.STALE
)
_SENSOR_FAULT_INT = int(SENSOR_FAULT_BITS)


@dataclass(frozen=True, slots=True)
class Sample:
    """One reading of every channel and the load cell.

    ``t_s`` is the rig's own timestamp in seconds. Temperatures that could not be read are NaN
    and have a fault bit in ``channel_status``.
    """

    t_s: float
    temps_c: tuple[float, ...]
    force_n: float
    channel_status: tuple[int, ...]
    status: int = 0
    seq: int = 0

    def temp_c(self, channel: int) -> float:
        return self.temps_c[channel]

    def sensor_fault(self, channel: int) -> ChannelStatus:
        """Fault bits of ``channel`` that make its temperature unusable (0 when it is fine)."""
        bits = self.channel_status[channel] & _SENSOR_FAULT_INT  # plain ints: this runs every period
        if not bits and not math.isfinite(self.temps_c[channel]):
            bits = ChannelStatus.TC_OPEN
        return ChannelStatus(bits) if bits else ChannelStatus.OK


@dataclass(frozen=True, slots=True)
class RigInfo:
    """What a rig says about itself; stored in every session."""

    backend: str  # "sim", "serial" or "emulated"
    n_channels: int
    port: str | None = None
    firmware_version: str | None = None
    details: dict = field(default_factory=dict)


class RigError(SmatuiError, RuntimeError):
    """A rig problem the technician must act on (the message says what to do)."""


class LinkLost(RigError):
    """The connection to the board is gone (no telemetry, port closed, board reset)."""


@runtime_checkable
class Rig(Protocol):
    """A bench rig: wires with heaters and thermocouples, and one load cell."""

    @property
    def info(self) -> RigInfo: ...

    def read_sample(self) -> Sample:
        """Latest sample of every channel. Raises LinkLost when the rig cannot be reached."""
        ...

    def set_duties(self, duties: Sequence[float]) -> None:
        """Apply one PWM duty (0..1) per channel. Raises LinkLost when the rig cannot be reached."""
        ...

    def all_off(self) -> None:
        """Every heater off, best effort. Never raises."""
        ...

    def close(self) -> None:
        """Heaters off and release the rig. Safe to call twice."""
        ...


def clamp_duty(duty: float) -> float:
    """Duties outside [0, 1] (or NaN) are a programming error upstream; never let them reach a heater."""
    if not math.isfinite(duty):
        return 0.0
    return min(1.0, max(0.0, float(duty)))
