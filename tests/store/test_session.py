import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from smatui.store.bundles import BundleRecord, BundleRegistry
from smatui.store.session import SessionError, SessionWriter, check_plain_name, read_session


def write_rows(w, n, start=0):
    for k in range(start, start + n):
        w.append_sample(k * 0.2, (30.0 + k, 25.0, 25.0, 25.0), 0.1 * k, 0.5, 0.4, k % 2, 1, 1, 1e-4, (0, 0, 0, 0), 0, k)


def test_round_trip_of_samples_cycles_events_and_metadata(tmp_path):
    meta = {"protocol": "fatigue", "controller": "C2", "t_set_c": 140.0, "model": {"a1": 0.98}, "seed": 3}
    with SessionWriter(tmp_path / "a.h5", n_channels=4, metadata=meta) as w:
        write_rows(w, 10)
        w.add_cycle(cycle=1, t_start_s=0.0, t_end_s=2.0, max_temp_c=39.0, f_max_n=0.9, n_samples=10)
        w.event(1.0, "note", "hello")
    s = read_session(tmp_path / "a.h5")
    assert s.status == "completed"
    assert len(s.samples) == 10
    assert s.samples["temp_c"].shape == (10, 4)
    assert s.samples["temp_c"][3, 0] == pytest.approx(33.0)
    assert s.cycles["f_max_n"][0] == pytest.approx(0.9)
    assert np.isnan(s.cycles["t_f_max_s"][0])
    assert s.events[0] == {"t_s": 1.0, "kind": "note", "message": "hello"}
    assert s.meta("model") == {"a1": 0.98}
    assert s.meta("controller") == "C2" and s.meta("seed") == 3
    assert s.meta("program_version")


def test_existing_session_is_never_overwritten(tmp_path):
    (tmp_path / "a.h5").write_bytes(b"precious")
    with pytest.raises(SessionError, match="already exists"):
        SessionWriter(tmp_path / "a.h5", n_channels=1, metadata={})
    assert (tmp_path / "a.h5").read_bytes() == b"precious"


def test_a_reader_sees_rows_while_the_writer_appends(tmp_path):
    path = tmp_path / "live.h5"
    w = SessionWriter(path, n_channels=4, metadata={"protocol": "fatigue"})
    write_rows(w, 5)
    w.flush()
    first = read_session(path)
    assert first.status == "running" and len(first.samples) == 5
    write_rows(w, 7, start=5)
    w.flush()
    assert len(read_session(path).samples) == 12
    w.close("aborted")
    assert read_session(path).status == "aborted"


WRITER = textwrap.dedent(
    """
    import sys, time
    from smatui.store.session import SessionWriter
    w = SessionWriter(sys.argv[1], n_channels=4, metadata={"protocol": "fatigue"})
    for k in range(1000):
        w.append_sample(k * 0.2, (30.0, 25.0, 25.0, 25.0), 0.0, 0.5, 0.5, 0, 1, 1, 0.0, (0, 0, 0, 0), 0, k)
    w.event(1.0, "checkpoint", "1000 rows")   # events flush
    print("flushed", flush=True)
    for k in range(1000, 1100):
        w.append_sample(k * 0.2, (30.0, 25.0, 25.0, 25.0), 0.0, 0.5, 0.5, 0, 1, 1, 0.0, (0, 0, 0, 0), 0, k)
    time.sleep(60)
    """
)


def test_after_sigkill_the_file_opens_with_everything_up_to_the_last_flush(tmp_path):
    path = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "flushed"
        time.sleep(0.2)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    s = read_session(path)
    assert s.interrupted
    assert len(s.samples) == 1000  # the last 100 rows were still in the buffer
    assert s.samples["seq"][-1] == 999
    assert [e["kind"] for e in s.events] == ["checkpoint"]


def test_reader_refuses_foreign_files_with_a_clear_message(tmp_path):
    import h5py

    with h5py.File(tmp_path / "other.h5", "w", libver="latest") as f:
        f["x"] = 1
    with pytest.raises(SessionError, match="not a smatui session"):
        read_session(tmp_path / "other.h5")
    with pytest.raises(SessionError, match="no session file"):
        read_session(tmp_path / "missing.h5")


@pytest.mark.parametrize("name", ["", "a/b", "../x", "x y", "-lead", "é", "a" * 65])
def test_names_that_are_not_plain_are_refused(name):
    with pytest.raises(SessionError, match="plain name"):
        check_plain_name(name)


def test_bundle_registry_round_trip_and_history(tmp_path):
    reg = BundleRegistry(tmp_path)
    reg.register(BundleRecord(id="B01", operator="ana", thermocouples=["ch0", "ch1"]))
    with pytest.raises(SessionError, match="already registered"):
        reg.register(BundleRecord(id="B01"))
    reg.record_session("B01", tmp_path / "s1.h5", 100, 140.0, "fatigue")
    reg.record_session("B01", tmp_path / "s2.h5", 50, 160.0, "lift")
    rec = reg.get("B01")
    assert rec.cycles_done == 150 and rec.highest_t_set_c == 160.0 and rec.state == "fatigued"
    assert rec.operator == "ana" and len(rec.sessions) == 2
    assert not list(tmp_path.glob(".bundles-*"))  # no temporary files left behind
