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


def _shaft_reference(p):
    n = p / np.linalg.norm(p)
    axis = np.array([-n[1], n[0], 0.0])
    s = np.linalg.norm(axis)
    return np.eye(3) if s < 1e-12 else se3.exp_so3(axis / s * math.atan2(s, n[2]))


def _deadband_reference(R_rel):
    twist = math.atan2(R_rel[1, 0] - R_rel[0, 1], R_rel[0, 0] + R_rel[1, 1])
    Rz = se3.exp_so3(np.array([0.0, 0.0, twist]))
    z = (R_rel @ Rz.T)[:, 2]
    tilt = math.atan2(math.hypot(z[0], z[1]), z[2])
    if tilt <= WRIST_TILT_DEADBAND_RAD:
        return Rz
    axis = np.array([-z[1], z[0], 0.0]) / math.hypot(z[0], z[1])
    return se3.exp_so3(axis * (tilt - WRIST_TILT_DEADBAND_RAD)) @ Rz


@given(unit, unit, st.floats(0.02, 0.2), st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
@settings(max_examples=300, deadline=None)
def test_tool_rotation_is_shaft_times_deadband_of_the_quaternion(x, y, z, q):
    from console.sim.orientation import tool_rotation

    if np.linalg.norm(q) < 1e-3:
        q = [1.0, 0.0, 0.0, 0.0]
    p = np.array([0.05 * x, 0.05 * y, z])
    R_rel = se3.quaternion_wxyz_to_matrix(np.asarray(q) / np.linalg.norm(q))
    if R_rel[2, 2] < -0.99:
        return  # tool turned (almost) right back: twist and tilt axis are ill-conditioned (tested below)
    expected = _shaft_reference(p) @ _deadband_reference(R_rel)
    assert np.allclose(tool_rotation(p, q), expected, atol=1e-12)
    assert np.allclose(shaft_rotation(p), _shaft_reference(p), atol=1e-14)
    assert np.allclose(wrist_deadband(R_rel), _deadband_reference(R_rel), atol=1e-12)


def test_tool_turned_right_back_gives_a_rotation_not_nan():
    R_rel = se3.exp_so3(np.array([0.0, math.pi, 0.0]))
    out = wrist_deadband(R_rel)
    assert np.allclose(out.T @ out, np.eye(3), atol=1e-12)
    assert tilt_of(out) == pytest.approx(math.pi - WRIST_TILT_DEADBAND_RAD, abs=1e-9)
