"""Frame codec and messages of the smatui serial link, protocol version 3 (firmware/PROTOCOL.md).

Frame: ``A5 5A TYPE SEQ LEN PAYLOAD[LEN] CRC16``; CRC-16/CCITT-FALSE (``binascii.crc_hqx`` with init
0xFFFF) over TYPE..PAYLOAD, stored little-endian like every other field. Each side numbers its frames
with its own 8-bit sequence counter so the receiver can count lost frames. The decoder resyncs the
same way as the firmware's (drop one byte and rescan), so both sides agree on the shared test vectors.
"""

from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass, field

PROTO_VERSION = 3
SYNC = b"\xa5\x5a"
HEADER_LEN = 5
MAX_PAYLOAD = 64
MAX_FRAME = HEADER_LEN + MAX_PAYLOAD + 2

# Host -> MCU
T_HELLO_REQ = 0x01
T_SET_DUTY = 0x02
T_PING = 0x03
T_SET_CONFIG = 0x04
T_CLEAR_FAULT = 0x05
T_GET_CONFIG = 0x06
# MCU -> host
T_HELLO = 0x81
T_ACK = 0x82
T_CONFIG = 0x83
T_TELEMETRY = 0x84

# ACK results
R_OK, R_BAD_LENGTH, R_BAD_VALUE, R_UNKNOWN_TYPE, R_UNKNOWN_PARAM, R_OLD_SEQ = range(6)
RESULT_NAMES = {
    0: "ok",
    1: "bad length",
    2: "bad value",
    3: "unknown type",
    4: "unknown parameter",
    5: "old sequence number (a replayed SET_DUTY)",
}

# CLEAR_FAULT's optional flags byte: also release the over-temperature and uncommanded-heat latches of wires that
# have cooled. Sent only on the operator's acknowledgement, never by itself.
CLEAR_TEMP_LATCHES = 0x01

# SET_CONFIG parameters
P_TELEM_PERIOD_MS = 1
P_WATCHDOG_MS = 2
P_CUTOFF_C16 = 3
P_STALE_MS = 4
P_N_WIRES = 5
P_HX_TARE = 6
P_HX_SCALE = 7  # float32 bits: newtons per count

DUTY_FULL = 10000  # duty 1.0
TEMP_INVALID = -32768  # no usable reading
FOUND_HX711 = 0x80
MAX_WIRES = 4
FORCE_AGE_NEVER = 0xFFFF  # no usable HX711 conversion yet

# TELEMETRY force_flags: what the firmware's HX711 checks say (firmware/core/sma_sensors.h)
HX_STUCK_LOW = 0x01
HX_STUCK_VALUE = 0x02
HX_SETTLING = 0x04
HX_RATE_10HZ = 0x08

# Thermocouple amplifier per wire (TELEMETRY chip_ids): the high byte of its device ID
CHIP_NONE = 0x00
CHIP_MCP9600 = 0x40
CHIP_MCP9601 = 0x41
CHIP_NAMES = {CHIP_NONE: None, CHIP_MCP9600: "MCP9600", CHIP_MCP9601: "MCP9601"}


def crc16(data: bytes) -> int:
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True, slots=True)
class Frame:
    type: int
    seq: int
    payload: bytes = b""


def encode_frame(type_: int, seq: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((type_ & 0xFF, seq & 0xFF, len(payload))) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


class FrameDecoder:
    """Turns a byte stream into valid frames; counts CRC failures and bytes dropped while resyncing."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.junk_bytes = 0
        self.frames = 0

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out: list[Frame] = []
        buf = self._buf
        while buf:
            if buf[0] != 0xA5:
                # Skip straight to the next possible start: same result as dropping one byte at a time.
                nxt = buf.find(0xA5, 1)
                k = len(buf) if nxt < 0 else nxt
                del buf[:k]
                self.junk_bytes += k
                continue
            if len(buf) < 2:
                break
            if buf[1] != 0x5A:
                del buf[:1]
                self.junk_bytes += 1
                continue
            if len(buf) < HEADER_LEN:
                break
            length = buf[4]
            if length > MAX_PAYLOAD:
                del buf[:1]
                self.junk_bytes += 1
                continue
            total = HEADER_LEN + length + 2
            if len(buf) < total:
                break
            body = bytes(buf[2 : HEADER_LEN + length])
            (want,) = struct.unpack_from("<H", buf, HEADER_LEN + length)
            if crc16(body) != want:
                self.crc_errors += 1
                self.junk_bytes += 1
                del buf[:1]
                continue
            out.append(Frame(body[0], body[1], body[3:]))
            self.frames += 1
            del buf[:total]
        return out


class SeqTracker:
    """Counts frames missing from an 8-bit sequence (a gap of k means k frames were lost)."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.lost = 0
        self.received = 0

    def see(self, seq: int) -> int:
        gap = 0 if self.last is None else (seq - self.last - 1) & 0xFF
        self.last = seq
        self.lost += gap
        self.received += 1
        return gap

    def reset(self) -> None:
        self.last = None


# ---- messages ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Hello:
    proto_version: int
    n_wires: int
    max_wires: int
    sensors_found: int
    reset_flags: int
    fw_version: str

    @classmethod
    def from_payload(cls, p: bytes) -> Hello:
        if len(p) < 5:
            raise ValueError("HELLO payload too short")
        return cls(p[0], p[1], p[2], p[3], p[4], p[5:].decode("ascii", "replace"))

    def to_payload(self) -> bytes:
        return bytes((self.proto_version, self.n_wires, self.max_wires, self.sensors_found, self.reset_flags)) + (
            self.fw_version.encode("ascii")
        )

    def mcp9600_found(self, wire: int) -> bool:
        return bool(self.sensors_found & (1 << wire))

    @property
    def hx711_found(self) -> bool:
        return bool(self.sensors_found & FOUND_HX711)


@dataclass(frozen=True, slots=True)
class Ack:
    acked_type: int
    acked_seq: int
    result: int

    @classmethod
    def from_payload(cls, p: bytes) -> Ack:
        if len(p) != 3:
            raise ValueError("ACK payload must be 3 bytes")
        return cls(p[0], p[1], p[2])

    def to_payload(self) -> bytes:
        return bytes((self.acked_type, self.acked_seq, self.result))


_CONFIG = struct.Struct("<HHhHBif")


@dataclass(frozen=True, slots=True)
class Config:
    telem_period_ms: int
    watchdog_ms: int
    cutoff_c16: int
    stale_ms: int
    n_wires: int
    hx_tare: int
    hx_scale_n: float

    @classmethod
    def from_payload(cls, p: bytes) -> Config:
        if len(p) != _CONFIG.size:
            raise ValueError(f"CONFIG payload must be {_CONFIG.size} bytes")
        return cls(*_CONFIG.unpack(p))

    def to_payload(self) -> bytes:
        return _CONFIG.pack(
            self.telem_period_ms,
            self.watchdog_ms,
            self.cutoff_c16,
            self.stale_ms,
            self.n_wires,
            self.hx_tare,
            self.hx_scale_n,
        )

    @property
    def cutoff_c(self) -> float:
        return self.cutoff_c16 / 16.0


@dataclass(frozen=True, slots=True)
class WireTelemetry:
    temp_c16: int
    age_ms: int
    duty: int  # applied, 0..DUTY_FULL
    status: int

    @property
    def temp_c(self) -> float:
        return math.nan if self.temp_c16 == TEMP_INVALID else self.temp_c16 / 16.0


_TEL_HEAD = struct.Struct("<IBBH")
_TEL_WIRE = struct.Struct("<hHHB")
_TEL_TAIL = struct.Struct("<ii")
_TEL_EXT = struct.Struct("<HBBH")  # v2: force_age_ms, force_flags, i2c_recoveries, tx_dropped; then 2 bytes per wire


@dataclass(frozen=True, slots=True)
class Telemetry:
    t_ms: int
    status: int
    mcu_crc_errors: int
    wires: tuple[WireTelemetry, ...]
    hx_raw: int
    force_mn: int
    # v2 extension (None / empty when a v1 frame is parsed)
    force_age_ms: int | None = None  # since the last usable HX711 conversion, FORCE_AGE_NEVER = never
    force_flags: int = 0  # HX_* bits
    i2c_recoveries: int = 0  # I2C bus recoveries since boot (wraps at 256)
    tx_dropped: int = 0  # answers the board dropped to keep room for telemetry (wraps at 65536)
    chip_ids: tuple[int, ...] = ()  # CHIP_* per wire
    chip_resets: tuple[int, ...] = ()  # per wire: times the chip was found reset and re-configured (wraps at 256)

    @classmethod
    def from_payload(cls, p: bytes) -> Telemetry:
        if len(p) < _TEL_HEAD.size:
            raise ValueError("TELEMETRY payload too short")
        t_ms, status, n, crc_err = _TEL_HEAD.unpack_from(p)
        v1_len = _TEL_HEAD.size + n * _TEL_WIRE.size + _TEL_TAIL.size
        if n > MAX_WIRES or len(p) not in (v1_len, v1_len + _TEL_EXT.size + 2 * n):
            raise ValueError("TELEMETRY payload length does not match its wire count")
        wires = tuple(WireTelemetry(*_TEL_WIRE.unpack_from(p, _TEL_HEAD.size + i * _TEL_WIRE.size)) for i in range(n))
        hx_raw, force_mn = _TEL_TAIL.unpack_from(p, _TEL_HEAD.size + n * _TEL_WIRE.size)
        if len(p) == v1_len:
            return cls(t_ms, status, crc_err, wires, hx_raw, force_mn)
        age, flags, recoveries, dropped = _TEL_EXT.unpack_from(p, v1_len)
        chips = p[v1_len + _TEL_EXT.size :]
        return cls(
            t_ms,
            status,
            crc_err,
            wires,
            hx_raw,
            force_mn,
            age,
            flags,
            recoveries,
            dropped,
            tuple(chips[0::2]),
            tuple(chips[1::2]),
        )

    def to_payload(self) -> bytes:
        out = _TEL_HEAD.pack(self.t_ms, self.status, len(self.wires), self.mcu_crc_errors)
        out += b"".join(_TEL_WIRE.pack(w.temp_c16, w.age_ms, w.duty, w.status) for w in self.wires)
        out += _TEL_TAIL.pack(self.hx_raw, self.force_mn)
        if self.force_age_ms is None:
            return out
        n = len(self.wires)
        chips = list(self.chip_ids) + [0] * (n - len(self.chip_ids))
        resets = list(self.chip_resets) + [0] * (n - len(self.chip_resets))
        out += _TEL_EXT.pack(self.force_age_ms, self.force_flags, self.i2c_recoveries, self.tx_dropped)
        return out + bytes(b for pair in zip(chips, resets) for b in pair)

    @property
    def force_age_s(self) -> float | None:
        """Age of the force reading in seconds; None when unknown (v1) or no conversion yet."""
        if self.force_age_ms is None or self.force_age_ms == FORCE_AGE_NEVER:
            return None
        return self.force_age_ms / 1000.0

    def chip_name(self, wire: int) -> str | None:
        """'MCP9600', 'MCP9601' or None (no chip, or unknown from a v1 frame)."""
        if wire >= len(self.chip_ids):
            return None
        return CHIP_NAMES.get(self.chip_ids[wire], f"unknown 0x{self.chip_ids[wire]:02x}")


# ---- host commands ----------------------------------------------------------------------------------


def duty_to_wire(duty: float) -> int:
    """0..1 -> 0..DUTY_FULL; anything not a finite number in range is a bug upstream and becomes 0 or full."""
    if not math.isfinite(duty) or duty <= 0:
        return 0
    return min(DUTY_FULL, int(round(duty * DUTY_FULL)))


def set_duty_payload(duties: list[int] | tuple[int, ...]) -> bytes:
    if len(duties) > MAX_WIRES:
        raise ValueError(f"at most {MAX_WIRES} duties")
    return bytes((len(duties),)) + b"".join(struct.pack("<H", d) for d in duties)


def set_config_payload(param: int, value: int | float) -> bytes:
    if param == P_HX_SCALE:
        (bits,) = struct.unpack("<i", struct.pack("<f", float(value)))
        return struct.pack("<Bi", param, bits)
    return struct.pack("<Bi", param, int(value))


_PARSERS = {
    T_HELLO: Hello.from_payload,
    T_ACK: Ack.from_payload,
    T_CONFIG: Config.from_payload,
    T_TELEMETRY: Telemetry.from_payload,
}


def parse_message(frame: Frame):
    """The typed message of an MCU frame, or the frame itself for other types. Raises ValueError on a bad payload."""
    parser = _PARSERS.get(frame.type)
    return parser(frame.payload) if parser else frame


@dataclass
class Encoder:
    """Numbers outgoing frames."""

    seq: int = 0
    sent: int = field(default=0)

    def frame(self, type_: int, payload: bytes = b"") -> tuple[int, bytes]:
        seq = self.seq
        self.seq = (self.seq + 1) & 0xFF
        self.sent += 1
        return seq, encode_frame(type_, seq, payload)
