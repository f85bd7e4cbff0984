"""The bundle registry under concurrent writers, kills and corruption (issue 11, point 5)."""

import multiprocessing as mp
import os
import stat

import pytest

from smatui.store.bundles import BundleRecord, BundleRegistry
from smatui.store.reindex import reindex
from smatui.store.session import SessionError, SessionWriter


def _record_many(args):
    folder, bundle, n = args
    reg = BundleRegistry(folder)
    for k in range(n):
        reg.record_session(bundle, f"{folder}/{bundle}_{k}.h5", 10, 120.0 + k, "fatigue", sim_state=[{"k": k}])
    return bundle


def test_eight_concurrent_writers_keep_all_eight_bundles(tmp_path):
    ctx = mp.get_context("spawn")
    bundles = [f"B{i}" for i in range(8)]
    with ctx.Pool(8) as pool:
        pool.map(_record_many, [(str(tmp_path), b, 5) for b in bundles])
    got = BundleRegistry(tmp_path).load()
    assert sorted(got) == bundles
    for b in bundles:
        assert len(got[b].sessions) == 5 and got[b].cycles_done == 50
        assert got[b].sim_state == [{"k": 4}]
    assert not list(tmp_path.glob(".bundles-*.json"))


def test_registry_is_world_readable(tmp_path):
    BundleRegistry(tmp_path).save(BundleRecord(id="B1"))
    assert stat.S_IMODE(os.stat(tmp_path / "bundles.json").st_mode) == 0o644


def test_stale_temp_files_of_a_killed_writer_are_removed(tmp_path):
    stale = tmp_path / ".bundles-abc123.json"
    stale.write_text("{half")
    BundleRegistry(tmp_path).save(BundleRecord(id="B1"))
    assert not stale.exists()


def test_a_corrupt_registry_is_one_line_and_reindex_fixes_it(tmp_path):
    w = SessionWriter(
        tmp_path / "B7_run.h5",
        n_channels=1,
        metadata={"protocol": "fatigue", "controller": "C1", "t_set_c": 150.0, "bundle_id": "B7"},
    )
    w.append_sample(0.2, (30.0,), 0.1, 0.5, 0.4, 0, 1, 1, 0.0, (0,), 0, 1)
    for c in (1, 2, 3):
        w.add_cycle(cycle=c, t_start_s=0.0, t_end_s=1.0, n_samples=1)
    w.close("completed")
    for junk in ("{not json", "[1, 2]", '{"bundles": [1]}', '{"bundles": {"B1": 3}}'):
        (tmp_path / "bundles.json").write_text(junk)
        with pytest.raises(SessionError, match="reindex") as info:
            BundleRegistry(tmp_path).load()
        assert "\n" not in str(info.value)
    result = reindex(tmp_path)
    assert result.moved_aside and os.path.exists(result.moved_aside)
    rec = BundleRegistry(tmp_path).get("B7")
    assert rec.cycles_done == 3 and rec.highest_t_set_c == 150.0 and rec.state == "fatigued"
    assert rec.sessions == [str(tmp_path / "B7_run.h5")]


def test_reindex_finds_a_session_the_registry_never_heard_of_and_keeps_registration(tmp_path):
    reg = BundleRegistry(tmp_path)
    reg.register(BundleRecord(id="B2", operator="ana", model={"a1": 0.9}, sim_state=[{"h": 0.5}]))
    reg.record_session("B2", tmp_path / "B2_a.h5", 4, 130.0, "fatigue")  # a session file that was since removed
    # A run killed between closing its session and recording it:
    w = SessionWriter(
        tmp_path / "B2_b.h5",
        n_channels=1,
        metadata={"protocol": "fatigue", "controller": "C2", "t_set_c": 140.0, "bundle_id": "B2"},
    )
    w.add_cycle(cycle=1, t_start_s=0.0, t_end_s=1.0, n_samples=1)
    w.close("completed")
    (tmp_path / "cut.h5").write_bytes((tmp_path / "B2_b.h5").read_bytes()[:500])
    result = reindex(tmp_path)
    rec = reg.get("B2")
    assert rec.operator == "ana" and rec.model == {"a1": 0.9} and rec.sim_state == [{"h": 0.5}]
    assert rec.sessions == [str(tmp_path / "B2_b.h5")] and rec.cycles_done == 1 and rec.highest_t_set_c == 140.0
    assert [p for p, _ in result.skipped] == [str(tmp_path / "cut.h5")]
    # Recording the same session again (the killed run's CLI retried) does not count it twice.
    reg.record_session("B2", tmp_path / "B2_b.h5", 1, 140.0, "fatigue")
    assert reg.get("B2").cycles_done == 1


def test_a_bundle_runs_one_trial_at_a_time(tmp_path):
    reg = BundleRegistry(tmp_path)
    with reg.bundle_in_use("B1"):
        with pytest.raises(SessionError, match="in use by another run"):
            with BundleRegistry(tmp_path).bundle_in_use("B1"):
                pass
        with reg.bundle_in_use("B2"):
            pass
    with reg.bundle_in_use("B1"):
        pass
