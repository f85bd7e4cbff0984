"""One bad file never aborts a report (issue 11, points 2 and 3): each problem names its file, the good
files are reported, exit 3 says some were skipped, and a session whose writer died is flagged."""

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from smatui.cli import main
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import SimulatedRig


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """Three short C2 trials on the simulated rig (the report needs several temperatures)."""
    folder = tmp_path_factory.mktemp("good")
    for t_set in (120.0, 160.0, 200.0):
        clock = VirtualClock()
        rig = SimulatedRig(clock, bundle_key=f"G{t_set:g}")
        run_trial(TrialSpec("C2", t_set, 12, f"G{t_set:g}"), rig, clock, rig.nominal_model(), folder / f"g{t_set:g}.h5")
        rig.close()
    return folder


def _copy(good, folder, name):
    dst = folder / name
    shutil.copy(good / "g160.h5", dst)
    return dst


def _set_attr(path, key, value):
    with h5py.File(path, "a") as f:
        if value is None:
            del f.attrs[key]
        else:
            f.attrs[key] = value


def _bad_folder(good, folder):
    for p in good.glob("*.h5"):
        shutil.copy(p, folder / p.name)
    _set_attr(_copy(good, folder, "version_abc.h5"), "format_version", "abc")
    _set_attr(_copy(good, folder, "no_tset.h5"), "t_set_c", None)
    _set_attr(_copy(good, folder, "channel9.h5"), "channel", "9")
    with h5py.File(folder / "mark_only.h5", "w", libver="latest") as f:
        f.attrs["format"] = "smatui-session"
        f.attrs["format_version"] = 1
    (folder / "half_copied.h5").write_bytes((good / "g160.h5").read_bytes()[:200_000])
    zeros = _copy(good, folder, "zero_tail.h5")
    with h5py.File(zeros, "a") as f:  # what a half-copied file reads back: rows of zeros at the end
        n = f["samples"].shape[0]
        f["samples"][n // 2 :] = np.zeros(n - n // 2, dtype=f["samples"].dtype)
    running = _copy(good, folder, "writer_died.h5")
    with h5py.File(running, "a") as f:
        f["status"][()] = np.array(b"running".ljust(16), dtype="S16")
    return {
        "version_abc.h5": "format_version",
        "no_tset.h5": "t_set_c",
        "channel9.h5": "channel",
        "mark_only.h5": "no samples",
        "half_copied.h5": "truncated",
        "zero_tail.h5": "zeros",
    }


def test_all_good_files_exit_0(good, capsys):
    assert main(["report", str(good), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "skipped" not in doc and len(doc["trials"]) == 3


def test_bad_files_are_skipped_by_name_and_the_rest_reported(good, tmp_path, capsys):
    expected = _bad_folder(good, tmp_path)
    rc = main(["report", str(tmp_path), "--json"])
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert rc == 3
    skipped = {s["path"].rsplit("/", 1)[-1]: s["why"] for s in doc["skipped"]}
    assert sorted(skipped) == sorted(expected)
    for name, words in expected.items():
        assert words in skipped[name], (name, skipped[name])
    # the three good trials and the flagged one are reported
    assert len(doc["trials"]) == 4
    assert [f["path"].rsplit("/", 1)[-1] for f in doc["flagged"]] == ["writer_died.h5"]
    assert "running" in doc["flagged"][0]["why"]
    err_lines = captured.err.strip().splitlines()
    assert len(err_lines) == len(expected) + 1 and all(".h5" in line for line in err_lines)


def test_a_truncated_file_does_not_hang_the_report(good, tmp_path):
    for p in good.glob("*.h5"):
        shutil.copy(p, tmp_path / p.name)
    (tmp_path / "cut.h5").write_bytes((good / "g120.h5").read_bytes()[:5000])
    r = subprocess.run(
        [sys.executable, "-m", "smatui.cli", "report", str(tmp_path)], capture_output=True, text=True, timeout=120
    )  # before the check, the SWMR open of cut.h5 never returned
    assert r.returncode == 3 and "cut.h5" in r.stderr and "truncated" in r.stderr


def test_nothing_usable_is_exit_2_naming_the_first_problem(tmp_path, good, capsys):
    (tmp_path / "cut.h5").write_bytes((good / "g120.h5").read_bytes()[:5000])
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "cut.h5" in err
