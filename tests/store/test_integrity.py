"""Nothing lost, nothing silently wrong: damaged files, full disks, write failures, names (issue 11)."""

import subprocess
import sys
import textwrap
from datetime import datetime

import numpy as np
import pytest

from smatui.store.catalog import session_info
from smatui.store.safe_open import DamagedFileError, check_intact
from smatui.store.session import (
    NAME_MAX,
    SessionError,
    SessionWriteError,
    SessionWriter,
    check_plain_name,
    default_session_name,
    read_session,
)


def write_rows(w, n, start=0):
    for k in range(start, start + n):
        w.append_sample(0.2 + k * 0.2, (30.0 + k,), 0.1 * k, 0.5, 0.4, 0, 1, 1, 0.0, (0,), 0, k + 1)


def make_session(path, rows=5000, status="completed"):
    w = SessionWriter(
        path,
        n_channels=1,
        metadata={"protocol": "fatigue", "controller": "C2", "t_set_c": 140.0, "bundle_id": "B1", "channel": 0},
    )
    write_rows(w, rows)
    w.add_cycle(cycle=1, t_start_s=0.0, t_end_s=2.0, max_temp_c=39.0, f_max_n=0.9, n_samples=10)
    w.close(status)
    return path


# --- truncated files ------------------------------------------------------------------------------------
def test_truncated_files_are_reported_as_damaged_at_once(tmp_path):
    full = make_session(tmp_path / "full.h5")
    data = full.read_bytes()
    cuts = [100, 2000, 10_000, len(data) // 2, len(data) - 1]
    for cut in cuts:
        (tmp_path / f"cut{cut}.h5").write_bytes(data[:cut])
    # In a child with a timeout: before the check, the SWMR open of a cut file hung for ever.
    code = textwrap.dedent(f"""
        from smatui.store.session import read_session, SessionError
        for cut in {cuts}:
            try:
                read_session(r"{tmp_path}/cut%d.h5" % cut)
                print("opened", cut)
            except SessionError as exc:
                print("refused", cut, exc)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    lines = out.strip().splitlines()
    assert len(lines) == len(cuts), out
    assert all(line.startswith("refused") and "truncated" in line and "cut" in line for line in lines), out
    check_intact(full)  # the whole file passes


def test_not_hdf5_and_tiny_files_are_damaged(tmp_path):
    (tmp_path / "text.h5").write_text("hello, this is not HDF5 at all " * 10)
    (tmp_path / "tiny.h5").write_bytes(b"\x89HDF")
    for name in ("text.h5", "tiny.h5"):
        with pytest.raises(DamagedFileError):
            check_intact(tmp_path / name)
        info = session_info(tmp_path / name)
        assert info.damaged and info.problem


def test_a_live_file_being_written_passes_the_check(tmp_path):
    w = SessionWriter(tmp_path / "live.h5", n_channels=1, metadata={})
    for block in range(5):
        write_rows(w, 3000, start=block * 3000)
        w.flush()
        check_intact(tmp_path / "live.h5")
        assert len(read_session(tmp_path / "live.h5").samples) == (block + 1) * 3000
    w.close("completed")


def test_zero_filled_rows_are_detected(tmp_path):
    w = SessionWriter(tmp_path / "z.h5", n_channels=1, metadata={})
    write_rows(w, 10)
    for _ in range(6):  # rows whose bytes are all zero, as a half-copied file reads back
        w.append_sample(0.0, (0.0,), 0.0, 0.0, 0.0, 0, 0, 0, 0.0, (0,), 0, 0)
    w.close("completed")
    s = read_session(tmp_path / "z.h5")
    assert s.zero_rows_from == 10
    assert make_session(tmp_path / "ok.h5", rows=20) and read_session(tmp_path / "ok.h5").zero_rows_from is None


# --- write failures -------------------------------------------------------------------------------------
class _FailingFlush:
    """A dataset whose flush fails like a full disk (h5py raises RuntimeError with HDF5's errno text)."""

    def __init__(self, ds):
        self._ds = ds

    def __getattr__(self, name):
        return getattr(self._ds, name)

    def __setitem__(self, key, value):
        self._ds[key] = value

    def flush(self):
        raise RuntimeError(
            "Unable to flush dataset (file write failed: errno = 28, error message = 'No space left on device')"
        )


def test_an_injected_write_failure_is_seen_at_once_and_never_completed(tmp_path):
    path = tmp_path / "f.h5"
    w = SessionWriter(path, n_channels=1, metadata={})
    write_rows(w, 100)
    w.flush()
    w._datasets["samples"] = _FailingFlush(w._datasets["samples"])
    write_rows(w, 50, start=100)
    with pytest.raises(SessionWriteError, match="disk is full") as info:
        w.flush()
    assert info.value.disk_full and w.broken
    with pytest.raises(SessionWriteError):
        write_rows(w, 3000, start=150)  # every later write fails too: nothing is silently dropped
    with pytest.raises(SessionWriteError):
        w.close("completed")
    s = read_session(path)
    assert s.status == "fault"
    assert len(s.samples) == 100 and s.zero_rows_from is None
    assert s.samples["seq"][-1] == 100


@pytest.fixture
def tiny_disk(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_real_full_disk_raises_and_keeps_the_flushed_rows(tiny_disk):
    path = tiny_disk / "full.h5"
    w = SessionWriter(path, n_channels=1, metadata={})
    with pytest.raises(SessionWriteError, match="disk is full"):
        write_rows(w, 100_000)
    flushed = w.samples_written
    assert 0 < flushed < 100_000
    with pytest.raises(SessionWriteError):
        w.close("completed")
    s = read_session(path)
    assert s.status != "completed"
    assert len(s.samples) == flushed and s.zero_rows_from is None
    assert (np.diff(s.samples["seq"]) == 1).all()


def test_a_session_that_cannot_be_created_says_why(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    with pytest.raises(SessionError, match="cannot create the sessions folder"):
        SessionWriter(blocker / "s.h5", n_channels=1, metadata={})


def test_two_writers_with_one_name_the_loser_gets_a_session_error(tmp_path):
    w = SessionWriter(tmp_path / "same.h5", n_channels=1, metadata={})
    with pytest.raises(SessionError, match="already exists"):
        SessionWriter(tmp_path / "same.h5", n_channels=1, metadata={})
    w.close("completed")


# --- names ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["s1\n", "s1\r\n", "a\nb", "B" * (NAME_MAX + 1)])
def test_names_with_newlines_or_too_long_are_refused(name):
    with pytest.raises(SessionError, match="plain name"):
        check_plain_name(name)


def test_default_session_name_of_a_long_bundle_id_stays_a_plain_name():
    bundle = "B" * NAME_MAX
    name = default_session_name(bundle, "fatigue_C1", 137.5, now=datetime(2026, 1, 2, 3, 4, 5))
    assert check_plain_name(name, "session name") == name
    assert name.endswith("_fatigue_C1_137.5C_20260102-030405") and name.startswith("BBBB")
