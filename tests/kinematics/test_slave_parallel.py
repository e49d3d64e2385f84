"""Slave parallel stage: the closed form satisfies the report's equations, the numerical forward kinematics
inverts it, and the chosen geometry keeps strokes and conditioning in bounds over the workspace."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from console.kinematics import slave
from console.kinematics._slave_parallel import platform_pose
from console.kinematics.limits import WorkspaceError

GEOM = slave.default_slave_geometry()
LIM = GEOM.limits
NO_ACT = slave.SlaveActuators(*[0.0] * 6)


def joints_at(tilt_rad, azimuth_rad, depth_m, roll_rad=0.3, t5=0.2, t6=-0.4):
    R = Rotation.from_euler("ZYZ", [azimuth_rad, tilt_rad, roll_rad - azimuth_rad])
    serial = slave.SerialJoints(*R.as_euler("ZYX"), depth_m, t5, t6)
    T = slave.forward_kinematics(slave.SlaveJoints(serial, NO_ACT))
    return slave.inverse_kinematics(T, previous=slave.SlaveJoints(serial, NO_ACT))


def workspace_grid(n_tilt=6, n_az=12, n_depth=6):
    for tilt in np.linspace(0.0, LIM.cone_half_angle_rad * 0.9999, n_tilt):
        for az in np.linspace(-math.pi, math.pi, n_az, endpoint=False):
            for d in np.linspace(LIM.insertion_min_m * 1.0001, LIM.insertion_max_m * 0.9999, n_depth):
                yield tilt, az, d


workspace = st.builds(
    joints_at,
    st.floats(0.0, LIM.cone_half_angle_rad * 0.999),
    st.floats(-math.pi, math.pi),
    st.floats(LIM.insertion_min_m * 1.001, LIM.insertion_max_m * 0.999),
    st.floats(-math.pi, math.pi),
)


@settings(max_examples=100, deadline=None)
@given(workspace)
def test_closed_form_satisfies_3_18_3_20_3_22_and_3_34_to_3_37(joints):
    pj = slave.parallel_joints(joints)
    R, W = platform_pose(pj.t_p1_rad, pj.t_p2_rad, pj.t_p3_m, pj.t_p4_rad, pj.t_p5_rad)
    R, W = np.array(R).reshape(3, 3), np.array(W)
    G = GEOM.T_m_f
    Rb = slave.link_poses(joints)["tool_arm"][:3, :3]
    n_f, d = Rb[:, 2], joints.serial.theta_s4_m
    n_m = G[:3, :3] @ n_f
    p_m = (G @ np.r_[-(GEOM.tool_arm_length_m - d) * n_f, 1.0])[:3]  # (3.16)
    np.testing.assert_allclose(R[:, 2], n_m, atol=1e-14)  # (3.17)-(3.18)
    assert W @ n_m == pytest.approx(p_m @ n_m, abs=1e-14)  # (3.19)-(3.20)
    np.testing.assert_allclose(W + GEOM.p_wy_m * R[:, 1], p_m, atol=1e-14)  # (3.21)-(3.22)
    assert np.linalg.norm(W + R @ GEOM.s1w_m - GEOM.p_o1m_m) == pytest.approx(pj.l1_m, abs=1e-15)  # (3.34)
    assert np.linalg.norm(W + R @ GEOM.s2w_m - GEOM.p_o2m_m) == pytest.approx(pj.l2_m, abs=1e-15)  # (3.35)
    c, s = math.cos(pj.t_p6_rad), math.sin(pj.t_p6_rad)
    R_ball = G[:3, :3].T @ R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # (3.36)-(3.37)
    np.testing.assert_allclose(R_ball, Rb, atol=1e-14)
    np.testing.assert_allclose(joints.actuators[:4], (pj.t_p3_m, pj.l1_m, pj.l2_m, pj.t_p6_rad), atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(workspace)
def test_numerical_parallel_fk_inverts_the_closed_form_ik(joints):
    for seed in (None, joints):
        found = slave.parallel_forward_kinematics(joints.actuators, seed=seed)
        np.testing.assert_allclose(found.serial, joints.serial, atol=1e-9)
        fk = slave.forward_kinematics
        np.testing.assert_allclose(fk(found), fk(joints), atol=1e-9)
        assert found.actuators == joints.actuators


def test_parallel_fk_seeded_from_a_neighbour_converges():
    a, b = joints_at(0.40, 1.0, 0.12), joints_at(0.38, 1.05, 0.118)
    found = slave.parallel_forward_kinematics(a.actuators, seed=b, gripper_opening_m=0.004)
    np.testing.assert_allclose(found.serial, a.serial, atol=1e-9)
    assert found.gripper_opening_m == 0.004


def test_parallel_fk_rejects_lengths_outside_the_stroke():
    act = joints_at(0.1, 0.0, 0.1).actuators._replace(t_p3_m=0.5)
    with pytest.raises(WorkspaceError) as err:
        slave.parallel_forward_kinematics(act)
    assert err.value.limit == "t_p3_m"


def test_parallel_fk_reports_lengths_that_do_not_assemble_without_nan():
    act = joints_at(0.1, 0.0, 0.1).actuators._replace(l1_m=LIM.lead_screw_max_m, l2_m=LIM.lead_screw_min_m)
    with pytest.raises(WorkspaceError) as err:
        slave.parallel_forward_kinematics(act)
    assert err.value.limit in ("assembly_residual_m", "cone_half_angle_rad", "insertion_m")
    assert math.isfinite(err.value.value)


def test_parallel_fk_rejects_nan_actuators():
    act = joints_at(0.1, 0.0, 0.1).actuators._replace(l2_m=math.nan)
    with pytest.raises(ValueError, match="finite"):
        slave.parallel_forward_kinematics(act)


def _lengths(tilt, az, d):
    return np.array(joints_at(tilt, az, d).actuators[:3])


def test_lead_screws_stay_within_stroke_over_the_workspace():
    lengths = np.array([_lengths(*p) for p in workspace_grid()])
    assert lengths.min() >= LIM.lead_screw_min_m and lengths.max() <= LIM.lead_screw_max_m
    # The documented range of the design (assets/slave_geometry.json): 0.157-0.375 m.
    assert 0.150 < lengths.min() < 0.165 and 0.365 < lengths.max() < 0.380


def test_no_singularity_over_the_workspace():
    # d(t_p3, l1, l2)/d(tilt about x, tilt about y, insertion): smallest singular value bounded away from 0.
    eps = 1e-6
    worst = math.inf
    for tilt, az, d in workspace_grid(5, 8, 5):
        n = Rotation.from_euler("ZYZ", [az, tilt, -az])
        base = _lengths(tilt, az, d)
        cols = []
        for axis in ((1, 0, 0), (0, 1, 0)):
            tilted = (Rotation.from_rotvec(eps * np.array(axis)) * n).as_euler("ZYZ")
            cols.append((_tilted_lengths(tilted, d) - base) / eps)
        cols.append((_lengths(tilt, az, d + eps) - base) / eps)
        worst = min(worst, np.linalg.svd(np.array(cols).T, compute_uv=False)[-1])
    assert worst > 0.03  # m/rad; the design's minimum is ~0.047


def _tilted_lengths(zyz, d):
    R = Rotation.from_euler("ZYZ", zyz)
    serial = slave.SerialJoints(*R.as_euler("ZYX"), d, 0.0, 0.0)
    T = slave.forward_kinematics(slave.SlaveJoints(serial, NO_ACT))
    return np.array(slave.inverse_kinematics(T).actuators[:3])
