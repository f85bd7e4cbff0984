"""Taring on the real firmware in the emulator: the tare goes into the board's configuration (its EEPROM), and a
board without a load cell is refused in one line."""

import pytest

from smatui.procedures.tare import TareError, tare_load_cell
from smatui.rig.emulated import HX_COUNTS_PER_N, HX_OFFSET_COUNTS, open_emulated_rig, toolchain_problem

pytestmark = [
    pytest.mark.emulator,
    pytest.mark.skipif(toolchain_problem() is not None, reason=str(toolchain_problem())),
]


def test_the_board_stores_the_tare_and_reads_zero_after_it():
    rig = open_emulated_rig()
    try:
        res = tare_load_cell(rig)
        # The emulated limb presses 0.2 N on the plate at rest (its preload): the tare takes it away.
        assert res.offset_unit == "counts"
        assert res.offset == pytest.approx(HX_OFFSET_COUNTS + 0.2 * HX_COUNTS_PER_N, abs=30)
        assert res.zero_shift_n == pytest.approx(0.2, abs=0.01) and abs(res.residual_n) < 0.005
        assert res.noise_sd_n < 0.01 and "EEPROM" in res.stored
        assert rig.config.hx_tare == res.offset  # what the firmware keeps for every later run
        assert abs(rig.read_sample().force_n) < 0.01
    finally:
        rig.close()


def test_a_board_without_a_load_cell_is_refused():
    rig = open_emulated_rig(hx711=False)
    try:
        with pytest.raises(TareError, match="no reading.*HX711"):
            tare_load_cell(rig)
        assert rig.config.hx_tare == HX_OFFSET_COUNTS  # nothing changed
    finally:
        rig.close()
