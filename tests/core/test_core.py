"""The shared vocabulary: one error base, one Phase, a string-valued RunStatus, fault records, the window rule."""

import json
import subprocess
import sys

import numpy as np
import pytest

from smatui.analysis.importers import ImportFormatError, WireMappingError
from smatui.control import calibration as thermal_calibration
from smatui.core.errors import CalibrationError, SmatuiError
from smatui.core.faults import FaultRecord
from smatui.core.model import ModelError
from smatui.core.phases import PHASE_HEAT, Phase, as_phase_codes
from smatui.core.status import RunStatus
from smatui.core.windows import paper_window, window_c1, window_c2
from smatui.procedures.fatigue import TrialError
from smatui.rig.base import LinkLost, RigError
from smatui.store.safe_open import DamagedFileError
from smatui.store.session import RUN_STATUSES, SessionError
from smatui.vision import calibration as camera_calibration
from smatui.vision.cameras import CameraError


@pytest.mark.parametrize(
    "cls",
    [
        RigError,
        LinkLost,
        SessionError,
        ModelError,
        TrialError,
        ImportFormatError,
        WireMappingError,
        CalibrationError,
        CameraError,
        DamagedFileError,
    ],
)
def test_every_error_derives_from_the_package_base(cls):
    assert issubclass(cls, SmatuiError)


def test_a_damaged_file_is_still_the_os_error_its_failed_open_would_be():
    assert issubclass(DamagedFileError, OSError)


def test_import_errors_are_not_module_import_errors():
    assert not issubclass(ImportFormatError, ImportError)
    assert issubclass(ImportFormatError, ValueError)


def test_one_calibration_error_for_model_and_camera():
    assert thermal_calibration.CalibrationError is camera_calibration.CalibrationError is CalibrationError


def test_run_status_keeps_the_strings_of_json_and_sessions():
    assert RunStatus.COMPLETED == "completed"
    assert f"{RunStatus.FAULT}: x" == "fault: x"
    assert json.dumps({"status": RunStatus.ABORTED}) == '{"status": "aborted"}'
    assert RUN_STATUSES == ("completed", "aborted", "fault")


def test_fault_record_text_is_the_one_line_message():
    rec = FaultRecord(
        "overtemp",
        "channel 0 at 171.0 degC, above the 155 degC limit: heaters off",
        "check the model and the thermocouple bond",
        sep="; ",
    )
    assert rec.text == (
        "channel 0 at 171.0 degC, above the 155 degC limit: heaters off; check the model and the thermocouple bond"
    )
    assert FaultRecord("x", "it broke", "").text == "it broke"
    with pytest.raises(AttributeError):
        rec.kind = "other"  # frozen


def test_one_phase_enum_with_the_analysis_aliases():
    assert PHASE_HEAT is Phase.HEAT
    assert as_phase_codes(["idle", "heat", "hold", "cool"]).tolist() == [0, 1, 2, 3]
    assert as_phase_codes(np.array([Phase.COOL, Phase.HEAT])).tolist() == [3, 1]


def test_window_rule():
    phase = np.array([0, 1, 1, 1, 3, 3], dtype=np.int8)
    assert window_c2(phase, 0, 6) == (1, 4)
    temp = np.array([30, 100, 135, 136, 137, 138, 120, 30], dtype=float)
    assert window_c1(temp, 0, 8, 140.0) == (4, 6)  # second half of [2, 6)
    assert paper_window("C1", 140.0, list(temp), [1] * 8) == (4, 6)
    assert paper_window("C2", None, [30.0] * 6, list(phase)) == (1, 4)
    assert paper_window("C1", 300.0, list(temp), [1] * 8) == (0, 0)


def test_core_imports_nothing_else_of_smatui():
    # The compiled hot path's shared library (smatui._hot__mypyc, where the compiled core.clock's code lives) is
    # no module of another layer: it runs a module's code only when that module itself is imported.
    code = (
        "import sys, smatui.core.errors, smatui.core.phases, smatui.core.status, smatui.core.faults, "
        "smatui.core.windows, smatui.core.model, smatui.core.clock, smatui.core.limits, smatui.core.hot_path; "
        "print(sorted(m for m in sys.modules if m.startswith('smatui.') and not m.startswith('smatui.core') "
        "and m != 'smatui._hot__mypyc'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_simulated_rig_no_longer_reaches_into_control():
    code = "import sys, smatui.rig.sim; print(sorted(m for m in sys.modules if m.startswith('smatui.control')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[]", out.stderr


def test_readme_lists_every_input_limit_as_the_table_has_it():
    """README's "Input limits" table is the one in core.limits (regenerate it with limits.table_markdown())."""
    from pathlib import Path

    from smatui.core import limits

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert limits.table_markdown().strip() in readme
