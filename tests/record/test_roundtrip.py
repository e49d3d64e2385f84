"""Round trip: what the loop produced is what reads back, bit for bit, with its config and events."""

from __future__ import annotations

import numpy as np

from console.record import Recorder, read_recording
from console.sim.samples import FIELDS, WIDTH, columns
from tests.record.sessions import record_world


def test_rows_read_back_equal_to_the_loops(session):
    rec = read_recording(session.path)
    assert rec.complete and not rec.truncated and rec.note is None
    assert rec.rows.shape == (len(session.rows), WIDTH) == session.rows.shape
    assert np.array_equal(rec.rows, session.rows)  # exact: shortest round-trip decimals
    assert rec.missing == ()
    assert np.array_equal(rec.column("slave_position_m"), columns(session.rows, "slave_position_m"))


def test_the_session_has_forces_and_events_worth_recording(session):
    # The fixture must exercise the channels the other tests check.
    assert np.linalg.norm(columns(session.rows, "environment_force_n"), axis=1).max() > 0.5
    assert session.events, "the press should trigger the force bound"


def test_config_changes_apply_from_the_row_after_them(session):
    rec = read_recording(session.path)
    assert [c["patch"] for c in rec.configs] == [None, {"tissue": {"stiffness_n_per_m": 900.0}}]
    assert rec.configs[0]["config"]["controller"] == session.controller
    assert rec.configs[0]["config"]["delay_ms"] == {"forward": session.delay_ms, "backward": session.delay_ms}
    # Patched before tick 250: row 250 (time 0.251 s) is the first under the new stiffness.
    assert rec.configs[1]["sample_index"] == 250
    assert rec.config_at(249)["tissue"]["stiffness_n_per_m"] == 500.0
    assert rec.config_at(250)["tissue"]["stiffness_n_per_m"] == 900.0
    idx = rec.config_index()
    assert idx[249] == 0 and idx[250] == 1 and idx[-1] == 1


def test_events_come_back_with_the_row_they_happened_in(session):
    rec = read_recording(session.path)
    assert [e["kind"] for e in rec.events] == [e["kind"] for e in session.events]
    t = rec.column("time_s")
    for e in rec.events:
        i = e["sample_index"]
        assert t[i - 1] <= e["time_s"] + 1e-12 if i > 0 else True
        assert t[min(i, rec.n - 1)] > e["time_s"] - 1e-12


def test_reads_from_bytes_and_streams_too(session):
    data = session.path.read_bytes()
    assert np.array_equal(read_recording(data).rows, session.rows)
    with open(session.path, "rb") as f:
        assert read_recording(f).n == len(session.rows)


def test_the_recording_switch_skips_chunks_while_off(tmp_path):
    # Off before tick 100, on again before tick 300: the rows between are not written, both changes are.
    s = record_world(
        tmp_path / "toggle.mcap", 400, patches={100: {"recording": False}, 300: {"recording": True}}
    )
    rec = read_recording(s.path)
    t_all, t_rec = columns(s.rows, "time_s"), rec.column("time_s")
    # Chunks of 10 ticks: the one holding the "off" change is kept, the one holding "on" too.
    assert np.array_equal(t_rec, np.concatenate([t_all[:110], t_all[300:]]))
    assert [c["patch"] for c in rec.configs[1:]] == [{"recording": False}, {"recording": True}]


def test_non_finite_values_travel_as_null_and_return_as_nan(tmp_path):
    rows = np.tile(np.arange(WIDTH, dtype=float), (10, 1))
    rows[:, 0] = np.arange(1, 11) * 1e-3
    rows[3, FIELDS.index("environment_force_n.2")] = np.nan
    rows[4, FIELDS.index("passivity_energy_j")] = np.inf
    with Recorder(path=tmp_path / "nan.mcap", config={"controller": "pd", "gains": {}, "delay_ms": {}}) as r:
        r.sink({"rows": rows, "events": [{"time_s": 0.002, "kind": "estop", "message": "x",
                                          "values": {"v": float("nan")}, "severity": "critical"}],
                "config_changes": []})  # fmt: skip
    rec = read_recording(tmp_path / "nan.mcap")
    expected = rows.copy()
    expected[4, FIELDS.index("passivity_energy_j")] = np.nan
    assert np.array_equal(rec.rows, expected, equal_nan=True)
    assert rec.events[0]["values"] == {"v": None}


def test_a_gap_in_the_loop_time_is_counted(tmp_path):
    rows = np.zeros((10, WIDTH))
    with Recorder(path=tmp_path / "gap.mcap", config={}) as r:
        for start in (0, 10, 40):  # rows 20-39 never arrive
            chunk = rows.copy()
            chunk[:, 0] = (np.arange(10) + start + 1) * 1e-3
            r.sink({"rows": chunk, "events": [], "config_changes": []})
    assert r.gaps == 1 and r.rows == 30


def test_the_fast_and_the_standard_encoder_write_the_same_values(monkeypatch):
    import json

    from console.record import channels as ch

    if ch._orjson is None:
        return  # only the standard encoder here: nothing to compare
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(10, WIDTH)) * 10.0 ** rng.integers(-12, 4, size=(10, WIDTH))
    rows[2, 5], rows[3, 7], rows[4, 9] = np.nan, np.inf, -np.inf
    fast = json.loads(ch.encode_samples(rows, 7))
    monkeypatch.setattr(ch, "_orjson", None)
    assert json.loads(ch.encode_samples(rows, 7)) == fast  # exact floats, nulls in the same places
