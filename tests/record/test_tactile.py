"""The ``/tactile`` channel: a palpation session's taxel frames, as the master received them, read back from
a real file; a session without palpation has no such channel and reads as before."""

from __future__ import annotations

import numpy as np
import pytest

from console.record import Recorder, read_recording
from console.record import channels as ch
from console.sim.commands import SetTissueScene
from console.sim.liveconfig import apply_patch, default_config
from console.sim.world import World, WorldParams
from tests.record.sessions import fake_link_snapshot, operator_target, record_world

TICKS = 400


@pytest.fixture(scope="module")
def palpation_session(tmp_path_factory):
    """A pressing session in the single-inclusion scene, with 50 ms of backward delay: the file, the rows
    and every frame the master received (logged here tick by tick, apart from the world's own log)."""
    path = tmp_path_factory.mktemp("tactile") / "palpation.mcap"
    config = apply_patch(default_config(), {"delay_ms": {"forward": 50, "backward": 50}})
    world = World(WorldParams(seed=0), config)
    world.handle(SetTissueScene({"scene": "single-inclusion", "seed": 0}))
    rig = world.palpation
    assert rig is not None
    recorder = Recorder(path=path, config=world.config.to_json(), snapshot=fake_link_snapshot).start()
    home = world.master.position_m.copy()
    seen: dict[float, np.ndarray] = {}
    rows = []
    for k in range(TICKS):
        world.set_target(operator_target(home, k))
        world.step()
        stamp = float(rig.received[-1])
        if np.isfinite(stamp) and stamp not in seen:
            seen[stamp] = rig.received[:-1].copy()
        if k % 10 == 9:
            chunk = world.drain_samples()
            rows.append(chunk["rows"])
            recorder.sink(chunk)
    recorder.close()
    assert recorder.error is None, recorder.error
    return path, np.concatenate(rows), seen


def test_frames_read_back_as_the_master_received_them(palpation_session):
    path, rows, seen = palpation_session
    rec = read_recording(path)
    frames = rec.tactile()
    assert frames.n == len(seen) > 100
    assert frames.pressure_kpa.shape == (len(seen), 8, 8)
    assert np.array_equal(frames.time_s, np.array(list(seen)))
    assert np.array_equal(frames.pressure_kpa.reshape(frames.n, -1), np.array(list(seen.values())))
    assert frames.pressure_kpa.max() > 1.0, "the session should press the patch"
    # 50 ms backward: every frame reaches the master 50 ms after the slave measured it.
    assert np.allclose(frames.received_s - frames.time_s, 0.050, atol=1.5e-3)
    assert set(frames.received_s) <= set(rows[:, 0])  # each arrives on a recorded row
    assert np.array_equal(rec.rows, rows)


def test_frames_come_at_the_arrays_rate(palpation_session):
    path, _, _ = palpation_session
    frames = read_recording(path).tactile()
    assert np.allclose(np.diff(frames.time_s), 1e-3)  # the default array samples at 1 kHz


def test_the_head_of_a_recording_keeps_the_frames_of_its_rows(palpation_session):
    path, rows, _ = palpation_session
    frames = read_recording(path).tactile()
    head = read_recording(path).head(200).tactile()
    assert 0 < head.n < frames.n
    assert head.received_s.max() <= rows[199, 0]
    assert np.array_equal(head.pressure_kpa, frames.pressure_kpa[: head.n])


def test_a_stream_read_whole_keeps_its_frames(palpation_session):
    path, _, seen = palpation_session
    with open(path, "rb") as f:
        rec = read_recording(f)
    assert rec.tactile().n == len(seen)


def test_a_session_without_palpation_has_no_tactile_channel(tmp_path):
    session = record_world(tmp_path / "plain.mcap", 200)
    rec = read_recording(session.path)
    assert np.array_equal(rec.rows, session.rows)
    assert rec.tactile().n == 0
    from mcap.reader import make_reader

    with open(session.path, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert ch.TACTILE not in topics and ch.SAMPLES in topics
