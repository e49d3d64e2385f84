"""Shaft-relative tool orientation and the wrist-tilt dead-band."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.kinematics import se3
from console.sim.orientation import WRIST_TILT_DEADBAND_RAD, shaft_rotation, wrist_deadband

unit = st.floats(-1.0, 1.0)


@given(unit, unit)
@settings(max_examples=200, deadline=None)
def test_shaft_rotation_takes_z_onto_the_shaft_without_twist(x, y):
    p = np.array([0.03 * x, 0.03 * y, 0.1])
    R = shaft_rotation(p)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.allclose(R[:, 2], p / np.linalg.norm(p), atol=1e-12)
    # Least rotation: its axis is perpendicular to both z and the shaft (no twist about either).
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    assert abs(w[2]) < 1e-12


def tilt_of(R):
    return math.acos(max(-1.0, min(1.0, R[2, 2])))


def test_small_tilt_is_dropped_and_twist_kept():
    twist = se3.exp_so3(np.array([0.0, 0.0, 0.7]))
    R = se3.exp_so3(np.array([0.02, -0.01, 0.0])) @ twist
    out = wrist_deadband(R)
    assert tilt_of(out) == 0.0
    assert math.atan2(out[1, 0], out[0, 0]) == pytest.approx(0.7, abs=1e-9)


@given(st.floats(0.0, 1.2), st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi))
@settings(max_examples=300, deadline=None)
def test_tilt_shrinks_by_the_deadband_continuously(tilt, direction, twist):
    axis = np.array([math.cos(direction), math.sin(direction), 0.0])
    R = se3.exp_so3(axis * tilt) @ se3.exp_so3(np.array([0.0, 0.0, twist]))
    out = wrist_deadband(R)
    assert np.allclose(out.T @ out, np.eye(3), atol=1e-12)
    assert tilt_of(out) == pytest.approx(max(tilt - WRIST_TILT_DEADBAND_RAD, 0.0), abs=1e-9)
