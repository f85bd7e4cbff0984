"""The headless run on the real firmware in simavr, in real time (one C2 cycle: 110 s)."""

import json
import subprocess
import sys

import pytest

from smatui.store.session import read_session

pytestmark = [pytest.mark.emulator, pytest.mark.slow]


def test_run_one_c2_cycle_on_the_emulated_firmware(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "smatui.cli",
            "run",
            "--rig",
            "emulated",
            "--controller",
            "C2",
            "--t-set",
            "140",
            "--cycles",
            "1",
            "--bundle",
            "EMU1",
            "--sessions",
            str(tmp_path),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "completed" and doc["cycles_completed"] == 1
    assert doc["samples"] == 551 and doc["max_temp_c"] <= 143.0
    assert doc["cycles"][0]["f_max_n"] > 0.5
    s = read_session(doc["session"])
    assert s.meta("firmware_version", "").startswith("smatui-fw")
    assert s.meta("rig")["backend"] == "emulated"
    final = s.meta("link_stats_final")
    assert final["telemetry_frames"] > 1000 and final["crc_errors"] == 0 and final["lost_frames"] == 0
    assert s.samples["lateness_s"].max() < 0.2  # a real-time run: no period missed
