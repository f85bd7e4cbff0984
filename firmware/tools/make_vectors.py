"""Write firmware/test_vectors.json: frames of protocol v2 and what they mean.

The meanings below are written by hand; the bytes come from smatui.rig.protocol. Both the Python tests
(tests/rig/test_protocol_vectors.py) and the firmware host tests (firmware/tests/test_core.c, which
rebuild each MCU frame from its fields with the firmware's own code) check every vector, so the two
implementations cannot drift apart. Run after a protocol change: python3 firmware/tools/make_vectors.py
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from smatui.rig import protocol as p  # noqa: E402

FW_VERSION = "smatui-fw 0.3.0"


def frame_vec(name, type_, seq, payload, fields, **extra):
    return {
        "kind": "frame",
        "name": name,
        "type": type_,
        "seq": seq,
        "hex": p.encode_frame(type_, seq, payload).hex(),
        "payload_hex": payload.hex(),
        "fields": fields,
        **extra,
    }


def telemetry_vec(name, seq, f):
    wires = tuple(
        p.WireTelemetry(f[f"w{i}_temp_c16"], f[f"w{i}_age_ms"], f[f"w{i}_duty"], f[f"w{i}_status"]) for i in range(f["n_wires"])
    )
    n = f["n_wires"]
    tel = p.Telemetry(
        f["t_ms"], f["status"], f["mcu_crc_errors"], wires, f["hx_raw"], f["force_mn"],
        f["force_age_ms"], f["force_flags"], f["i2c_recoveries"], f["tx_dropped"],
        tuple(f[f"w{i}_chip"] for i in range(n)), tuple(f[f"w{i}_chip_resets"] for i in range(n)),
    )
    return frame_vec(name, p.T_TELEMETRY, seq, tel.to_payload(), f)


def main() -> None:
    v = []
    v.append({"kind": "crc", "name": "crc16_ccitt_false_check", "ascii": "123456789", "crc": 0x29B1})
    v.append(frame_vec("hello_req", p.T_HELLO_REQ, 0, b"", {}, result=-1))
    v.append(frame_vec("ping", p.T_PING, 7, b"", {}, result=p.R_OK))
    v.append(frame_vec("clear_fault", p.T_CLEAR_FAULT, 8, b"", {}, result=p.R_OK))
    v.append(frame_vec("get_config", p.T_GET_CONFIG, 9, b"", {}, result=-1))
    # Protocol 3: every type checks its payload length; CLEAR_FAULT takes an optional flags byte.
    v.append(frame_vec("hello_req_with_payload_refused", p.T_HELLO_REQ, 20, b"\x00", {}, result=p.R_BAD_LENGTH))
    v.append(frame_vec("ping_with_payload_refused", p.T_PING, 21, b"\x01\x02", {}, result=p.R_BAD_LENGTH))
    v.append(frame_vec("get_config_with_payload_refused", p.T_GET_CONFIG, 22, b"\x06", {}, result=p.R_BAD_LENGTH))
    v.append(
        frame_vec(
            "clear_fault_release_latches", p.T_CLEAR_FAULT, 23, bytes([p.CLEAR_TEMP_LATCHES]), {}, result=p.R_OK
        )
    )
    v.append(frame_vec("clear_fault_unknown_flag_refused", p.T_CLEAR_FAULT, 24, b"\x02", {}, result=p.R_BAD_VALUE))
    v.append(frame_vec("clear_fault_two_bytes_refused", p.T_CLEAR_FAULT, 25, b"\x01\x00", {}, result=p.R_BAD_LENGTH))
    duties = [2500, 5000, 10000, 0]
    v.append(
        frame_vec(
            "set_duty_4",
            p.T_SET_DUTY,
            1,
            p.set_duty_payload(duties),
            {"n": 4, "d0": 2500, "d1": 5000, "d2": 10000, "d3": 0},
            result=p.R_OK,
        )
    )
    v.append(
        frame_vec("set_duty_2", p.T_SET_DUTY, 2, p.set_duty_payload([1, 9999]), {"n": 2, "d0": 1, "d1": 9999, "d2": 0, "d3": 0}, result=p.R_OK)
    )
    v.append(
        frame_vec(
            "set_duty_over_full_refused",
            p.T_SET_DUTY,
            3,
            p.set_duty_payload([10001, 0, 0, 0]),
            {"n": 4, "d0": 0, "d1": 0, "d2": 0, "d3": 0},
            result=p.R_BAD_VALUE,
        )
    )
    v.append(frame_vec("set_duty_bad_length", p.T_SET_DUTY, 4, b"\x04\x10\x00", {"n": 0, "d0": 0, "d1": 0, "d2": 0, "d3": 0}, result=p.R_BAD_LENGTH))
    v.append(
        frame_vec(
            "set_config_watchdog_300ms",
            p.T_SET_CONFIG,
            10,
            p.set_config_payload(p.P_WATCHDOG_MS, 300),
            {"param": p.P_WATCHDOG_MS, "value": 300},
            result=p.R_OK,
        )
    )
    v.append(
        frame_vec(
            "set_config_cutoff_200c",
            p.T_SET_CONFIG,
            11,
            p.set_config_payload(p.P_CUTOFF_C16, 200 * 16),
            {"param": p.P_CUTOFF_C16, "value": 3200},
            result=p.R_OK,
        )
    )
    v.append(
        frame_vec(
            "set_config_cutoff_above_limit_refused",
            p.T_SET_CONFIG,
            12,
            p.set_config_payload(p.P_CUTOFF_C16, 301 * 16),
            {"param": p.P_CUTOFF_C16, "value": 4816},
            result=p.R_BAD_VALUE,
        )
    )
    v.append(
        frame_vec(
            "set_config_period_70000_refused",
            p.T_SET_CONFIG,
            13,
            p.set_config_payload(p.P_TELEM_PERIOD_MS, 70000),
            {"param": p.P_TELEM_PERIOD_MS, "value": 70000},
            result=p.R_BAD_VALUE,
        )
    )
    v.append(
        frame_vec(
            "set_config_tare",
            p.T_SET_CONFIG,
            14,
            p.set_config_payload(p.P_HX_TARE, -123456),
            {"param": p.P_HX_TARE, "value": -123456},
            result=p.R_OK,
        )
    )
    scale_bits = struct.unpack("<i", struct.pack("<f", 5e-5))[0]
    v.append(
        frame_vec(
            "set_config_scale_5e-5",
            p.T_SET_CONFIG,
            15,
            p.set_config_payload(p.P_HX_SCALE, 5e-5),
            {"param": p.P_HX_SCALE, "value": scale_bits},
            result=p.R_OK,
        )
    )
    v.append(
        frame_vec(
            "set_config_cutoff_above_250c_refused",
            p.T_SET_CONFIG,
            17,
            p.set_config_payload(p.P_CUTOFF_C16, 250 * 16 + 1),
            {"param": p.P_CUTOFF_C16, "value": 4001},
            result=p.R_BAD_VALUE,
        )
    )
    v.append(
        frame_vec(
            "set_config_watchdog_above_1s_refused",
            p.T_SET_CONFIG,
            18,
            p.set_config_payload(p.P_WATCHDOG_MS, 1001),
            {"param": p.P_WATCHDOG_MS, "value": 1001},
            result=p.R_BAD_VALUE,
        )
    )
    v.append(frame_vec("unknown_param", p.T_SET_CONFIG, 16, struct.pack("<Bi", 99, 1), {"param": 99, "value": 1}, result=p.R_UNKNOWN_PARAM))

    hello = p.Hello(p.PROTO_VERSION, 4, 4, 0x8F, 0x02, FW_VERSION)
    v.append(
        frame_vec(
            "hello",
            p.T_HELLO,
            0,
            hello.to_payload(),
            {"proto_version": p.PROTO_VERSION, "n_wires": 4, "max_wires": 4, "sensors_found": 0x8F, "reset_flags": 2},
            fw_version=FW_VERSION,
        )
    )
    v.append(frame_vec("ack_ping", p.T_ACK, 3, p.Ack(p.T_PING, 7, p.R_OK).to_payload(), {"acked_type": p.T_PING, "acked_seq": 7, "result": 0}))
    v.append(
        frame_vec("ack_unknown_type", p.T_ACK, 200, p.Ack(0x7E, 255, p.R_UNKNOWN_TYPE).to_payload(), {"acked_type": 0x7E, "acked_seq": 255, "result": 3})
    )
    cfg = p.Config(100, 500, 4000, 500, 4, 84000, 5e-5)
    v.append(
        frame_vec(
            "config_defaults_calibrated",
            p.T_CONFIG,
            42,
            cfg.to_payload(),
            {"telem_period_ms": 100, "watchdog_ms": 500, "cutoff_c16": 4000, "stale_ms": 500, "n_wires": 4, "hx_tare": 84000, "hx_scale_n": 5e-5},
        )
    )
    v.append(
        telemetry_vec(
            "telemetry_4_wires_heating",
            17,
            {
                "t_ms": 123456,
                "status": 0,
                "n_wires": 4,
                "mcu_crc_errors": 2,
                "w0_temp_c16": 35 * 16 + 3, "w0_age_ms": 20, "w0_duty": 2500, "w0_status": 0,
                "w1_temp_c16": 120 * 16, "w1_age_ms": 60, "w1_duty": 5000, "w1_status": 0,
                "w2_temp_c16": 251 * 16, "w2_age_ms": 0, "w2_duty": 0, "w2_status": 0x30,
                "w3_temp_c16": -32768, "w3_age_ms": 65535, "w3_duty": 0, "w3_status": 0x2D,
                "hx_raw": 84000 + 40000, "force_mn": 2000, "hx_tare": 84000, "hx_scale_n": 5e-5,
                "force_age_ms": 12, "force_flags": p.HX_RATE_10HZ, "i2c_recoveries": 1, "tx_dropped": 300,
                "w0_chip": p.CHIP_MCP9600, "w0_chip_resets": 0, "w1_chip": p.CHIP_MCP9601, "w1_chip_resets": 2,
                "w2_chip": p.CHIP_MCP9600, "w2_chip_resets": 255, "w3_chip": p.CHIP_NONE, "w3_chip_resets": 0,
            },
        )
    )
    v.append(
        telemetry_vec(
            "telemetry_1_wire_watchdog_tripped",
            255,
            {
                "t_ms": 4294967295,
                "status": 0x04 | 0x10 | 0x20 | 0x40,
                "n_wires": 1,
                "mcu_crc_errors": 65535,
                "w0_temp_c16": -5 * 16, "w0_age_ms": 499, "w0_duty": 0, "w0_status": 0x20,
                "hx_raw": -8388608, "force_mn": -419430, "hx_tare": 0, "hx_scale_n": 5e-5,
                "force_age_ms": 65535, "force_flags": p.HX_STUCK_LOW | p.HX_STUCK_VALUE, "i2c_recoveries": 255,
                "tx_dropped": 65535, "w0_chip": p.CHIP_MCP9601, "w0_chip_resets": 7,
            },
        )
    )

    v.append(
        telemetry_vec(
            "telemetry_2_wires_uncommanded_heat_supply_off",
            17,
            {
                "t_ms": 123456,
                "status": 0x80,
                "n_wires": 2,
                "mcu_crc_errors": 0,
                "w0_temp_c16": 24 * 16, "w0_age_ms": 40, "w0_duty": 0, "w0_status": 0x20,
                "w1_temp_c16": 61 * 16, "w1_age_ms": 20, "w1_duty": 0, "w1_status": 0x80 | 0x20,
                "hx_raw": 84000, "force_mn": 0, "hx_tare": 84000, "hx_scale_n": 5e-5,
                "force_age_ms": 12, "force_flags": 0, "i2c_recoveries": 0,
                "tx_dropped": 0, "w0_chip": p.CHIP_MCP9600, "w0_chip_resets": 0,
                "w1_chip": p.CHIP_MCP9600, "w1_chip_resets": 0,
            },
        )
    )

    good = p.encode_frame(p.T_PING, 5, b"")
    bad_crc = bytearray(p.encode_frame(p.T_PING, 6, b""))
    bad_crc[-1] ^= 0x01
    v.append({"kind": "invalid", "name": "ping_bad_crc", "hex": bytes(bad_crc).hex(), "crc_errors": 1})
    wrong_sync = bytearray(good)
    wrong_sync[1] = 0x5B
    v.append({"kind": "invalid", "name": "ping_wrong_sync", "hex": bytes(wrong_sync).hex(), "crc_errors": 0})
    too_long = b"\xa5\x5a\x02\x00\x41" + bytes(70)
    v.append({"kind": "invalid", "name": "length_over_64", "hex": too_long.hex(), "crc_errors": 0})

    # A stream: junk, a good frame, a frame with a flipped payload byte, junk that holds a false sync, a good frame.
    f1 = p.encode_frame(p.T_SET_DUTY, 20, p.set_duty_payload([100, 200, 300, 400]))
    f2 = bytearray(p.encode_frame(p.T_SET_DUTY, 21, p.set_duty_payload([1, 2, 3, 4])))
    f2[7] ^= 0x40
    f3 = p.encode_frame(p.T_PING, 22, b"")
    stream = b"\x00\xff\xa5" + f1 + bytes(f2) + b"\xa5\x5a\x03" + f3
    dec = p.FrameDecoder()
    frames = dec.feed(stream)
    v.append(
        {
            "kind": "stream",
            "name": "junk_good_corrupt_falsesync_good",
            "hex": stream.hex(),
            "frames": len(frames),
            "seqs": [f.seq for f in frames],
            "crc_errors": dec.crc_errors,
            "junk_bytes": dec.junk_bytes,
        }
    )
    assert [f.seq for f in frames] == [20, 22], frames

    lines = ",\n".join("  " + json.dumps(x, separators=(", ", ": ")) for x in v)
    out = ROOT / "firmware" / "test_vectors.json"
    out.write_text('{"protocol_version": %d, "fw_version": "%s", "vectors": [\n%s\n]}\n' % (p.PROTO_VERSION, FW_VERSION, lines))
    print(f"wrote {len(v)} vectors to {out}")


if __name__ == "__main__":
    main()
