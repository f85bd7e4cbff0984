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
                rng.choice((rng.gauss(1.0, 0.5), float("nan"), -0.0)),
                rng.random(),
                rng.choice((0.0, rng.random())),
                rng.random() < 0.3,
                1 + k // 7,
                rng.choice((0, 1, 2, 3)),
                rng.choice((0.0, rng.uniform(0, 1e-3))),
                status,
                rng.choice((0, 0, 0x24)),
                k + 1,
            )
        )
    return rows


@pytest.mark.parametrize("n_channels", [1, 4])
@pytest.mark.parametrize("constant_status", [True, False])
def test_sample_block_matches_row_assignment(tmp_path, n_channels, constant_status):
    rows = _rows(n_channels, 300, constant_status)
    expected = np.zeros(len(rows), dtype=sample_dtype(n_channels))
    for i, row in enumerate(rows):
        expected[i] = row
    w = SessionWriter(tmp_path / "a.h5", n_channels=n_channels, metadata={})
    try:
        block = w._sample_block(rows)
    finally:
        w.close("completed")
    assert block.dtype == expected.dtype
    assert block.tobytes() == expected.tobytes()


def test_a_row_with_the_wrong_channel_count_is_refused(tmp_path):
    rows = _rows(4, 5, True)
    rows[2] = rows[2][:1] + (rows[2][1][:3],) + rows[2][2:]
    w = SessionWriter(tmp_path / "a.h5", n_channels=4, metadata={})
    try:
        with pytest.raises(ValueError):
            w._sample_block(rows)
    finally:
        w._rows = []
        w.close("completed")
