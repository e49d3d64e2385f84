"""A recording made before the record gained columns still reads: what it lacks as NaN, the rest as is."""

from __future__ import annotations

import numpy as np

from console.record import ReplaySource, read_recording
from console.record.writer import RecordingWriter
from console.sim.samples import GROUPS, WIDTH, columns, offset

#: The record's layout before the camera arm's joints joined it.
CAMERA_GROUPS = ("camera_pan_rad", "camera_tilt_rad", "camera_insertion_m", "camera_roll_rad")
OLD_GROUPS = tuple((name, width) for name, width in GROUPS if name not in CAMERA_GROUPS)


def test_a_recording_without_the_camera_joints_loads_and_replays(session, tmp_path):
    keep = np.concatenate([np.arange(WIDTH)[offset(name)] for name, _ in OLD_GROUPS])
    old_rows = session.rows[:, keep]
    assert old_rows.shape[1] == sum(width for _, width in OLD_GROUPS)
    path = tmp_path / "old.mcap"
    writer = RecordingWriter(path, groups=OLD_GROUPS)
    config = read_recording(session.path).configs[0]["config"]
    writer.write_config(0, 0.0, None, config, 1)
    for start in range(0, len(old_rows), 10):
        writer.write_samples(old_rows[start : start + 10], 2 + start)
    writer.close()

    rec = read_recording(path)
    assert rec.missing == CAMERA_GROUPS
    assert rec.n == len(session.rows)
    for name in CAMERA_GROUPS:
        assert np.isnan(rec.column(name)).all()
    for name, _ in OLD_GROUPS:
        assert np.array_equal(rec.column(name), columns(session.rows, name), equal_nan=True)
    assert np.isnan(rec.window(100, 110)[:, offset("camera_roll_rad")]).all()
    snap = ReplaySource(rec).snapshot(250)  # a replay of it draws as before: no camera arm
    assert snap["slave"]["pose"]["position_m"] == columns(session.rows, "slave_position_m")[250].tolist()
    assert "camera" not in snap


def test_a_new_recording_has_the_camera_joints(session):
    rec = read_recording(session.path)
    assert rec.missing == ()
    insertion = rec.column("camera_insertion_m")
    assert np.isfinite(insertion).all() and np.all((0.02 <= insertion) & (insertion <= 0.16))
