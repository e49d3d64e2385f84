"""The world reproduces the golden sessions (tests/sim/golden.py): every column of every tick of the 1 kHz
record, every event and the slave's end state.

Exact to the bit on the numpy and libm the goldens were written with; 1e-12 (m, N, rad, J) allows another
build's rounding of the same operations. The mode column and the events are compared exactly, and the
camera arm's joints are checked to stand at its home (the sessions do not move it).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from console.kinematics.scope import JOINT_NAMES, LIVE_SCOPE_HOME
from console.sim.samples import FIELDS
from tests.sim import golden

TOL = 1e-12
CAMERA_FIELDS = ("camera_pan_rad", "camera_tilt_rad", "camera_insertion_m", "camera_roll_rad")


@pytest.mark.parametrize("name", list(golden.TICKS))
def test_the_world_reproduces_the_golden_session(name):
    ref = np.load(golden.HERE / f"{name}.npz")
    w, rows, events = golden.run(name)
    assert rows.shape == ref["rows"].shape and FIELDS[-len(CAMERA_FIELDS) :] == CAMERA_FIELDS
    home = [getattr(LIVE_SCOPE_HOME, name) for name in JOINT_NAMES]
    assert np.array_equal(rows[:, -len(CAMERA_FIELDS) :], np.tile(home, (len(rows), 1)))
    mode = FIELDS.index("mode_code")
    assert np.array_equal(rows[:, mode], ref["rows"][:, mode])
    diff = np.abs(rows - ref["rows"])
    worst = np.unravel_index(np.argmax(diff), diff.shape)
    assert diff.max() <= TOL, f"tick {worst[0]}, column {FIELDS[worst[1]]}: off by {diff.max():.3g}"
    assert events == json.loads(str(ref["events"]))
    np.testing.assert_allclose(golden.end_state(w), ref["end"], rtol=0, atol=TOL)
    kinds = {e["kind"] for e in events}
    assert {"workspace_limit", "estop", "estop_reset"} <= kinds
