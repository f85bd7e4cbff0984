"""The Python codec against firmware/test_vectors.json (the firmware's host tests check the same file)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pytest

from smatui.rig import protocol as p
from smatui.rig.base import ChannelStatus, RigStatus

VECTORS_PATH = Path(__file__).resolve().parents[2] / "firmware" / "test_vectors.json"
DOC = json.loads(VECTORS_PATH.read_text())
VECTORS = DOC["vectors"]


def by_kind(kind):
    return [pytest.param(v, id=v["name"]) for v in VECTORS if v["kind"] == kind]


def test_file_is_for_this_protocol():
    assert DOC["protocol_version"] == p.PROTO_VERSION
    assert len(VECTORS) >= 20
    # One vector per line is what the C reader expects.
    lines = [ln for ln in VECTORS_PATH.read_text().splitlines() if '"kind"' in ln]
    assert len(lines) == len(VECTORS)


@pytest.mark.parametrize("v", by_kind("crc"))
def test_crc_check_value(v):
    assert p.crc16(v["ascii"].encode()) == v["crc"]


@pytest.mark.parametrize("v", by_kind("frame"))
def test_frame_decodes_and_encodes(v):
    raw = bytes.fromhex(v["hex"])
    dec = p.FrameDecoder()
    frames = dec.feed(raw)
    assert frames == [p.Frame(v["type"], v["seq"], bytes.fromhex(v["payload_hex"]))]
    assert dec.crc_errors == 0 and dec.junk_bytes == 0
    assert p.encode_frame(v["type"], v["seq"], bytes.fromhex(v["payload_hex"])) == raw


@pytest.mark.parametrize("v", by_kind("frame"))
def test_frame_meaning(v):
    frame = p.FrameDecoder().feed(bytes.fromhex(v["hex"]))[0]
    f = v["fields"]
    t = v["type"]
    if t == p.T_HELLO:
        hello = p.parse_message(frame)
        assert (hello.proto_version, hello.n_wires, hello.max_wires, hello.sensors_found, hello.reset_flags) == (
            f["proto_version"],
            f["n_wires"],
            f["max_wires"],
            f["sensors_found"],
            f["reset_flags"],
        )
        assert hello.fw_version == v["fw_version"] == DOC["fw_version"]
        assert [hello.mcp9600_found(i) for i in range(4)] == [True] * 4 and hello.hx711_found
    elif t == p.T_ACK:
        ack = p.parse_message(frame)
        assert (ack.acked_type, ack.acked_seq, ack.result) == (f["acked_type"], f["acked_seq"], f["result"])
    elif t == p.T_CONFIG:
        cfg = p.parse_message(frame)
        for k, val in f.items():
            got = getattr(cfg, k)
            assert got == pytest.approx(val, rel=1e-6) if isinstance(val, float) else got == val
        assert cfg.cutoff_c == f["cutoff_c16"] / 16
    elif t == p.T_TELEMETRY:
        tel = p.parse_message(frame)
        assert (tel.t_ms, tel.status, len(tel.wires), tel.mcu_crc_errors, tel.hx_raw, tel.force_mn) == (
            f["t_ms"],
            f["status"],
            f["n_wires"],
            f["mcu_crc_errors"],
            f["hx_raw"],
            f["force_mn"],
        )
        for i, w in enumerate(tel.wires):
            assert (w.temp_c16, w.age_ms, w.duty, w.status) == (
                f[f"w{i}_temp_c16"],
                f[f"w{i}_age_ms"],
                f[f"w{i}_duty"],
                f[f"w{i}_status"],
            )
            if w.temp_c16 == p.TEMP_INVALID:
                assert math.isnan(w.temp_c)
            else:
                assert w.temp_c == w.temp_c16 / 16
        assert (tel.force_age_ms, tel.force_flags, tel.i2c_recoveries, tel.tx_dropped) == (
            f["force_age_ms"],
            f["force_flags"],
            f["i2c_recoveries"],
            f["tx_dropped"],
        )
        assert tel.chip_ids == tuple(f[f"w{i}_chip"] for i in range(f["n_wires"]))
        assert tel.chip_resets == tuple(f[f"w{i}_chip_resets"] for i in range(f["n_wires"]))
        assert tel.to_payload() == frame.payload
        # Force is (raw - tare) * scale in mN, rounded, with the firmware's float32 arithmetic.
        scale = struct.unpack("<f", struct.pack("<f", f["hx_scale_n"]))[0]
        assert tel.force_mn == round((f["hx_raw"] - f["hx_tare"]) * scale * 1000)
    elif t == p.T_SET_DUTY:
        n = frame.payload[0] if frame.payload else 0
        if v["result"] == p.R_OK:
            assert len(frame.payload) == 1 + 2 * n
            duties = struct.unpack(f"<{n}H", frame.payload[1:])
            assert list(duties) + [0] * (4 - n) == [f[f"d{i}"] for i in range(4)]
            assert p.set_duty_payload(list(duties)) == frame.payload
    elif t == p.T_SET_CONFIG:
        param, value = struct.unpack("<Bi", frame.payload)
        assert (param, value) == (f["param"], f["value"])
        if param == p.P_HX_SCALE:
            assert p.set_config_payload(param, 5e-5) == frame.payload
        elif param != 99:
            assert p.set_config_payload(param, value) == frame.payload


def test_bits_match_the_rig_flags():
    v = next(v for v in VECTORS if v["name"] == "telemetry_4_wires_heating")
    f = v["fields"]
    assert ChannelStatus(f["w2_status"]) == ChannelStatus.OVERTEMP_CUTOFF | ChannelStatus.HEATER_DISABLED
    assert (
        ChannelStatus(f["w3_status"]) & ChannelStatus.TC_OPEN
        and ChannelStatus(f["w3_status"]) & ChannelStatus.SENSOR_MISSING
    )
    v = next(v for v in VECTORS if v["name"] == "telemetry_1_wire_watchdog_tripped")
    assert RigStatus(v["fields"]["status"]) == (
        RigStatus.WATCHDOG_TRIPPED | RigStatus.RESET_SEEN | RigStatus.HEAT_EXPIRED | RigStatus.FORCE_STUCK
    )
    assert v["fields"]["force_flags"] == p.HX_STUCK_LOW | p.HX_STUCK_VALUE


def test_v1_telemetry_still_parses():
    """A v1-length frame (no extension) parses, with the new fields unknown: old recordings stay readable."""
    wires = (p.WireTelemetry(35 * 16, 20, 0, 0),)
    v1 = p.Telemetry(10, 0, 0, wires, 5, 6)
    payload = v1.to_payload()
    assert len(payload) == 16 + 7
    tel = p.Telemetry.from_payload(payload)
    assert tel.force_age_ms is None and tel.force_age_s is None and tel.chip_ids == () and tel.chip_name(0) is None
    v2 = p.Telemetry(10, 0, 0, wires, 5, 6, 250, 0, 0, 0, (p.CHIP_MCP9601,), (1,))
    assert len(v2.to_payload()) == 22 + 9
    back = p.Telemetry.from_payload(v2.to_payload())
    assert back.force_age_s == 0.25 and back.chip_name(0) == "MCP9601"
    with pytest.raises(ValueError):
        p.Telemetry.from_payload(v2.to_payload()[:-1])


@pytest.mark.parametrize("v", by_kind("invalid"))
def test_invalid_bytes_rejected(v):
    dec = p.FrameDecoder()
    assert dec.feed(bytes.fromhex(v["hex"])) == []
    assert dec.crc_errors == v["crc_errors"]


@pytest.mark.parametrize("v", by_kind("stream"))
def test_stream_resync(v):
    raw = bytes.fromhex(v["hex"])
    dec = p.FrameDecoder()
    frames = dec.feed(raw)
    assert [f.seq for f in frames] == v["seqs"] and len(frames) == v["frames"]
    assert (dec.crc_errors, dec.junk_bytes) == (v["crc_errors"], v["junk_bytes"])
    # Byte by byte gives the same result as all at once.
    dec2 = p.FrameDecoder()
    frames2 = [f for b in raw for f in dec2.feed(bytes([b]))]
    assert frames2 == frames and (dec2.crc_errors, dec2.junk_bytes) == (dec.crc_errors, dec.junk_bytes)


def test_seq_tracker_counts_gaps_across_wrap():
    tr = p.SeqTracker()
    for s in [250, 251, 253, 254, 255, 0, 3]:
        tr.see(s)
    assert tr.lost == 1 + 2
    assert tr.received == 7


def test_duty_conversion_never_exceeds_full():
    assert p.duty_to_wire(0.0) == 0
    assert p.duty_to_wire(1.0) == p.DUTY_FULL
    assert p.duty_to_wire(2.0) == p.DUTY_FULL
    assert p.duty_to_wire(float("nan")) == 0
    assert p.duty_to_wire(-1) == 0
    assert p.duty_to_wire(0.12345) == 1234 or p.duty_to_wire(0.12345) == 1235


def test_oversized_payload_refused():
    with pytest.raises(ValueError):
        p.encode_frame(p.T_PING, 0, bytes(65))
    with pytest.raises(ValueError):
        p.set_duty_payload([0] * 5)
