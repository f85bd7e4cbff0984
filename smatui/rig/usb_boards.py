"""Finding the board on USB: the ids of the boards the firmware runs on, and the port a board has now."""

from __future__ import annotations

import os

from serial.tools import list_ports

from .base import RigError

#: USB ids of boards the firmware runs on: Arduino Mega 2560 (R3 and older), arduino.org Mega, CH340 clones.
MEGA_USB_IDS = {
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2A03, 0x0042): "Arduino Mega 2560 R3 (arduino.org)",
    (0x1A86, 0x7523): "CH340 USB serial (Mega clone)",
}


def find_boards() -> list[tuple[str, str]]:
    """(device, description) of every USB serial port whose id is a Mega 2560 or a common clone."""
    found = []
    for port in list_ports.comports():
        if port.vid is not None and (port.vid, port.pid) in MEGA_USB_IDS:
            found.append((port.device, MEGA_USB_IDS[(port.vid, port.pid)]))
    return sorted(found)


def usb_id_of(device: str) -> tuple[int, int, str | None] | None:
    """(vid, pid, serial number) of the USB serial port ``device``; None for a port that is not USB (or not there)."""
    real = os.path.realpath(device)
    for port in list_ports.comports():
        if port.vid is not None and (port.device == device or os.path.realpath(port.device) == real):
            return (port.vid, port.pid, getattr(port, "serial_number", None))
    return None


def find_port_by_usb_id(usb_id: tuple[int, int, str | None]) -> str | None:
    """The device name the board with this USB id has now (it may come back as /dev/ttyACM1 after a replug)."""
    vid, pid, serial_number = usb_id
    matches = [
        port.device
        for port in list_ports.comports()
        if (port.vid, port.pid) == (vid, pid)
        and (serial_number is None or getattr(port, "serial_number", None) == serial_number)
    ]
    if len(matches) == 1 or (serial_number is not None and matches):
        return sorted(matches)[0]
    return None  # gone, or several boards of that type without a serial number to tell them apart


def discover_port() -> str:
    boards = find_boards()
    if not boards:
        ids = ", ".join(f"{v:04x}:{pid:04x}" for v, pid in MEGA_USB_IDS)
        raise RigError(f"no Arduino Mega found on USB (looked for {ids}): plug the board in or pass --port")
    if len(boards) > 1:
        listing = ", ".join(f"{dev} ({desc})" for dev, desc in boards)
        raise RigError(f"several boards found: {listing}: pass --port to choose one")
    return boards[0][0]
