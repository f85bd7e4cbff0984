"""The writer's buffered rows become exactly the bytes a row-by-row structured assignment stores."""

import random

import numpy as np
import pytest

from smatui.store.session import SessionWriter, sample_dtype


def _rows(n_channels: int, n: int, constant_status: bool, seed: int = 0) -> list[tuple]:
    rng = random.Random(seed)
    flags = (0,) * n_channels
    rows = []
    for k in range(n):
        temps = tuple(rng.choice((rng.uniform(20, 250), float("nan"), -0.0, 24.0)) for _ in range(n_channels))
        status = flags if constant_status else tuple(rng.choice((0, 1, 0x21)) for _ in range(n_channels))
        rows.append(
            (
                k * 0.2 + rng.uniform(-1e-9, 1e-9),
                temps,
                rng.choice((rng.gauss(1.0, 0.5), float("nan"), -0.0, float("-inf"))),
                rng.random(),
                rng.choice((0.0, rng.random())),
                rng.random() < 0.3,
                1 + k // 7,
                rng.choice((0, 1, 2, 3, -1)),
                rng.choice((0.0, rng.uniform(0, 1e-3))),
                status,
                rng.choice((0, 0, 0x24, 0xFFFF)),
                k + 1,
            )
        )
    return rows


def _assigned(rows: list[tuple], n_channels: int) -> np.ndarray:
    """The reference: each row assigned to a structured array, with numpy's own conversions."""
    expected = np.zeros(len(rows), dtype=sample_dtype(n_channels))
    for i, row in enumerate(rows):
        expected[i] = row
    return expected


def _block(tmp_path, rows: list[tuple], n_channels: int) -> np.ndarray:
    w = SessionWriter(tmp_path / "a.h5", n_channels=n_channels, metadata={})
    try:
        return w._sample_block(rows)
    finally:
        w.sample_rows.take()
        w.close("completed")


@pytest.mark.parametrize("n_channels", [1, 4])
@pytest.mark.parametrize("constant_status", [True, False])
def test_sample_block_matches_row_assignment(tmp_path, n_channels, constant_status):
    rows = _rows(n_channels, 300, constant_status)
    expected = _assigned(rows, n_channels)
    block = _block(tmp_path, rows, n_channels)
    assert block.dtype == expected.dtype
    assert block.tobytes() == expected.tobytes()


def test_numbers_struct_does_not_pack_are_read_as_numpy_reads_them(tmp_path):
    # A float beyond float32 (a lying sensor), numpy scalars, a float where an integer goes, ints for floats.
    rows = _rows(4, 8, False)
    rows[1] = (rows[1][0], (1e39, -1e39, 3.4e38, 24), *rows[1][2:])
    rows[2] = rows[2][:2] + (np.float64(1e300),) + rows[2][3:5] + (np.bool_(True), np.int64(3)) + rows[2][7:]
    rows[3] = rows[3][:6] + (4.0,) + rows[3][7:]
    rows[4] = rows[4][:9] + ((np.uint8(1), 0, 0, 0x21),) + rows[4][10:]
    with np.errstate(over="ignore"):
        expected = _assigned(rows, 4)
        block = _block(tmp_path, rows, 4)
    assert block.tobytes() == expected.tobytes()
    assert np.isinf(block["temp_c"][1][:2]).all() and block["force_n"][2] == np.inf


@pytest.mark.parametrize(
    "bad",
    [
        lambda row: row[:6] + (2**40,) + row[7:],  # a cycle number beyond int32
        lambda row: row[:6] + (2**70,) + row[7:],  # beyond 64 bits
        lambda row: row[:10] + (-1,) + row[11:],  # negative status bits
        lambda row: row[:11] + (2**32,) + row[12:],  # a sequence number beyond uint32
        lambda row: row[:9] + ((0, 0, 256, 0),) + row[10:],  # a channel flag beyond a byte
    ],
)
def test_an_integer_that_does_not_fit_its_field_raises(tmp_path, bad):
    rows = _rows(4, 5, False)
    rows[2] = bad(rows[2])
    with pytest.raises((OverflowError, ValueError)):
        _block(tmp_path, rows, 4)


def test_a_row_with_the_wrong_channel_count_is_refused(tmp_path):
    rows = _rows(4, 5, True)
    rows[2] = rows[2][:1] + (rows[2][1][:3],) + rows[2][2:]
    w = SessionWriter(tmp_path / "a.h5", n_channels=4, metadata={})
    try:
        with pytest.raises(ValueError):
            w._sample_block(rows)
    finally:
        w.sample_rows.take()
        w.close("completed")
