"""The 4-DOF scope holder about the trocar, and the relative-motion convention X2 = R X1 + t."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.vision import Motion, ScopeHolder, ScopeJoints
from console.vision.pose import invert_T, transform_points

joints = st.builds(
    ScopeJoints,
    pan_rad=st.floats(-0.7, 0.7),
    tilt_rad=st.floats(-0.7, 0.7),
    insertion_m=st.floats(0.02, 0.25),
    roll_rad=st.floats(-math.pi, math.pi),
)


def test_zero_pivots_look_down_the_fulcrum_axis():
    T = ScopeHolder().T_fulcrum_cam(ScopeJoints(0.0, 0.0, 0.1, 0.0))
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.1])


@settings(max_examples=50, deadline=None)
@given(q=joints)
def test_the_optical_axis_passes_through_the_fulcrum(q):
    T = ScopeHolder().T_fulcrum_cam(q)
    lens, axis = T[:3, 3], T[:3, 2]
    np.testing.assert_allclose(np.cross(axis, lens), 0.0, atol=1e-12)
    assert np.linalg.norm(lens) == pytest.approx(q.insertion_m)


@settings(max_examples=50, deadline=None)
@given(q=joints)
def test_inverse_kinematics_recovers_the_joints(q):
    holder = ScopeHolder()
    back = holder.joints_for_lens(holder.T_fulcrum_cam(q)[:3, 3], q.roll_rad)
    np.testing.assert_allclose(holder.T_fulcrum_cam(back), holder.T_fulcrum_cam(q), atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(q1=joints, q2=joints)
def test_motion_from_poses_maps_camera1_to_camera2(q1, q2):
    holder = ScopeHolder()
    T1, T2 = holder.T_fulcrum_cam(q1), holder.T_fulcrum_cam(q2)
    m = Motion.from_poses(T1, T2)
    X_fulcrum = np.array([[0.01, -0.02, 0.18], [0.0, 0.0, 0.15]])
    X1 = transform_points(invert_T(T1), X_fulcrum)
    X2 = transform_points(invert_T(T2), X_fulcrum)
    np.testing.assert_allclose(X1 @ m.R_cam2_cam1.T + m.t_cam2_cam1_m, X2, atol=1e-12)
    np.testing.assert_allclose(m.c2_in_cam1_m, transform_points(invert_T(T1), T2[:3, 3]), atol=1e-12)


def test_motion_json_round_trip_and_scaling():
    m = Motion.from_poses(
        ScopeHolder().T_fulcrum_cam(ScopeJoints(-0.04, 0, 0.12, 0)),
        ScopeHolder().T_fulcrum_cam(ScopeJoints(0.04, 0, 0.12, 0.03)),
    )
    back = Motion.from_json(m.to_json())
    np.testing.assert_allclose(back.R_cam2_cam1, m.R_cam2_cam1, atol=1e-15)
    assert m.scaled(1.1).baseline_m == pytest.approx(1.1 * m.baseline_m)


def test_joint_limits_are_enforced():
    with pytest.raises(ValueError, match="pivot"):
        ScopeHolder().T_fulcrum_cam(ScopeJoints(1.2, 0, 0.1, 0))
    with pytest.raises(ValueError, match="insertion"):
        ScopeHolder().T_fulcrum_cam(ScopeJoints(0, 0, 0.5, 0))
