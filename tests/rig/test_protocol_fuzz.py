"""Property-based fuzz of the Python frame decoder: random and corrupted streams never crash it and never get a
corrupt frame accepted. (The firmware's C decoder gets the same treatment in firmware/tests/test_core.c.)"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smatui.rig import protocol as p

frames_st = st.lists(
    st.tuples(st.integers(0, 255), st.binary(max_size=p.MAX_PAYLOAD)),
    min_size=1,
    max_size=8,
)
# Streams rich in sync bytes and small lengths reach every decoder state.
noisy_bytes = st.lists(
    st.sampled_from([0xA5, 0x5A, 0x00, 0x01, 0x40, 0x41, 0xFF]) | st.integers(0, 255), max_size=600
).map(bytes)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(noisy_bytes, st.integers(1, 50))
def test_random_bytes_never_crash_and_frames_come_from_the_stream(data, chunk):
    dec = p.FrameDecoder()
    got = []
    for i in range(0, len(data), chunk):
        got += dec.feed(data[i : i + chunk])
    for f in got:
        # Anything accepted is a real, CRC-valid frame made of contiguous bytes of the input.
        assert p.encode_frame(f.type, f.seq, f.payload) in data
    assert dec.junk_bytes <= len(data)


@settings(max_examples=300, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(frames_st, st.data())
def test_one_corruption_loses_only_the_frame_it_hits(frames, data):
    encoded = [p.encode_frame(t, i, payload) for i, (t, payload) in enumerate(frames)]
    stream = bytearray(b"".join(encoded))
    starts = [sum(len(e) for e in encoded[:i]) for i in range(len(encoded))]
    victim = data.draw(st.integers(0, len(frames) - 1))
    pos = starts[victim] + data.draw(st.integers(0, len(encoded[victim]) - 1))
    how = data.draw(st.sampled_from(["flip", "delete", "insert"]))
    if how == "flip":
        stream[pos] ^= data.draw(st.integers(1, 255))
    elif how == "delete":
        del stream[pos]
    else:
        stream.insert(pos, data.draw(st.integers(0, 255)))
    # Idle bytes after the last frame, as on a live link: a length corrupted upwards then fails and the
    # decoder rescans what that candidate had swallowed.
    stream += bytes(p.MAX_FRAME)
    got = p.FrameDecoder().feed(bytes(stream))
    originals = {i: p.Frame(t, i, payload) for i, (t, payload) in enumerate(frames)}
    for f in got:
        assert f.seq in originals and f == originals[f.seq], "a corrupt frame was accepted"
    if how == "flip":
        assert victim not in {f.seq for f in got}
    recovered = {f.seq for f in got}
    assert set(originals) - {victim} <= recovered, "an untouched frame was lost by the resync"


@settings(max_examples=200)
@given(frames_st, st.lists(st.integers(1, 40), min_size=1, max_size=10))
def test_chunking_does_not_matter(frames, chunks):
    stream = b"".join(p.encode_frame(t, i, payload) for i, (t, payload) in enumerate(frames))
    dec = p.FrameDecoder()
    got, i, k = [], 0, 0
    while i < len(stream):
        n = chunks[k % len(chunks)]
        got += dec.feed(stream[i : i + n])
        i, k = i + n, k + 1
    assert got == [p.Frame(t, i, payload) for i, (t, payload) in enumerate(frames)]
    assert dec.crc_errors == 0


@settings(max_examples=200)
@given(st.binary(max_size=300))
def test_message_parsers_raise_only_valueerror(payload):
    for t in (p.T_HELLO, p.T_ACK, p.T_CONFIG, p.T_TELEMETRY, 0x42):
        try:
            p.parse_message(p.Frame(t, 0, payload[: p.MAX_PAYLOAD]))
        except ValueError:
            pass
