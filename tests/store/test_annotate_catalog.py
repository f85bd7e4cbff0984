"""The store's small helpers: notes added to a closed session, and the light listing of sessions."""

import json

from smatui.store.annotate import add_session_attrs
from smatui.store.catalog import recent_sessions, session_info
from smatui.store.session import SessionWriter, read_session


def _session(path, status="completed"):
    with SessionWriter(
        path, n_channels=1, metadata={"protocol": "fatigue", "controller": "C1", "t_set_c": 140.0, "bundle_id": "B01"}
    ) as w:
        w.append_sample(0.0, (30.0,), 0.1, 0.0, 0.0, 0, 1, 1, 0.0, (0,), 0, 0)
        w.add_cycle(
            cycle=1,
            t_start_s=0.0,
            t_end_s=1.0,
            max_temp_c=30.0,
            f_max_n=0.1,
            t_f_max_s=0.0,
            window_start_s=0.0,
            window_end_s=1.0,
            n_samples=1,
            limited_fraction=0.0,
        )
    return path


def test_added_attributes_read_back_as_metadata(tmp_path):
    path = _session(tmp_path / "s.h5")
    add_session_attrs(path, {"link_stats_final": {"frames": 12, "crc_errors": 0}})
    assert read_session(path).meta("link_stats_final") == {"crc_errors": 0, "frames": 12}


def test_catalog_lists_sessions_without_reading_samples(tmp_path):
    _session(tmp_path / "a.h5")
    (tmp_path / "broken.h5").write_bytes(b"not hdf5")
    info = session_info(tmp_path / "a.h5")
    assert (info.protocol, info.controller, info.t_set_c, info.bundle, info.status, info.cycles) == (
        "fatigue",
        "C1",
        140.0,
        "B01",
        "completed",
        1,
    )
    assert [s.name for s in recent_sessions(tmp_path)] == ["a"]
    assert json.loads(json.dumps(info.t_set_c)) == 140.0
