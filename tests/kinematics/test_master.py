"""Master kinematics: product of exponentials against the report's closed form, Modern Robotics and
finite differences; batched against per-item."""

import math

import modern_robotics as mr
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from console.kinematics import master, master_jacobian, se3
from console.kinematics.limits import WorkspaceError

GEOMETRIES = [master.MasterGeometry(), master.MasterGeometry(0.31, 0.0), master.MasterGeometry(0.1, 0.3)]
joints = arrays(float, 6, elements=st.floats(-3.2, 3.2, allow_nan=False, allow_infinity=False))


def random_q(n, seed=0):
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, size=(n, 6))


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_fk_equals_closed_form_3_41(geometry):
    q = random_q(2000)
    np.testing.assert_allclose(
        master.forward_kinematics(q, geometry), master.forward_kinematics_closed_form(q, geometry), atol=1e-12
    )


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_fk_equals_modern_robotics_fkinspace(geometry):
    s_list = se3.swap_twist_order(master.twists(geometry)).T  # columns (omega, v)
    for q in random_q(200, seed=1):
        expected = mr.FKinSpace(master.zero_pose(geometry), s_list, q)
        np.testing.assert_allclose(master.forward_kinematics(q, geometry), expected, atol=1e-12)


def test_fk_equals_generic_product_of_exponentials():
    q = random_q(500, seed=2)
    expected = se3.product_of_exponentials(master.twists(), q, master.zero_pose())
    np.testing.assert_allclose(master.forward_kinematics(q), expected, atol=1e-12)


def test_zero_configuration_is_g_m0_of_3_39():
    g = master.MasterGeometry(h_m=0.2, w_m=0.04)
    expected = np.eye(4)
    expected[:3, 3] = (0.0, -0.04, 0.2)
    np.testing.assert_array_equal(master.forward_kinematics(np.zeros(6), g), expected)


@settings(max_examples=60, deadline=None)
@given(joints)
def test_fk_rotation_is_orthonormal(q):
    T = master.forward_kinematics(q)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_body_jacobian_matches_finite_differences(geometry):
    eps = 1e-6
    for q in random_q(50, seed=3):
        T_inv = se3.inverse(master.forward_kinematics(q, geometry))
        J = master.body_jacobian(q, geometry)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            fk = master.forward_kinematics
            dT = (fk(q + dq, geometry) - fk(q - dq, geometry)) / (2 * eps)
            np.testing.assert_allclose(J[:, i], se3.twist_vee(T_inv @ dT), atol=1e-8)


def test_body_jacobian_equals_modern_robotics_jacobianbody():
    g = master.MasterGeometry()
    # Body screw axes: Ad_{g(0)^-1} of the space twists, then reordered to (omega, v) for MR.
    b_list = se3.swap_twist_order(se3.adjoint(se3.inverse(master.zero_pose(g))) @ master.twists(g).T, axis=0)
    for q in random_q(100, seed=4):
        expected = se3.swap_twist_order(mr.JacobianBody(b_list, q), axis=0)
        np.testing.assert_allclose(master.body_jacobian(q, g), expected, atol=1e-12)


@pytest.mark.parametrize("shape", [(7,), (3, 5), (2, 1, 4)])
def test_batched_results_equal_per_item_results(shape):
    q = np.random.default_rng(5).uniform(-3, 3, size=(*shape, 6))
    T, J = master.forward_kinematics(q), master.body_jacobian(q)
    T2, J2 = master.forward_kinematics_and_jacobian(q)
    assert T.shape == (*shape, 4, 4) and J.shape == (*shape, 6, 6)
    np.testing.assert_array_equal(T, T2)
    np.testing.assert_array_equal(J, J2)
    for idx in np.ndindex(*shape):
        np.testing.assert_allclose(T[idx], master.forward_kinematics(q[idx]), atol=1e-15)
        np.testing.assert_allclose(J[idx], master.body_jacobian(q[idx]), atol=1e-15)


def test_scalar_path_accepts_lists_and_tuples():
    q = [0.1, 0.2, 0.01, 0.3, 0.4, 0.5]
    np.testing.assert_array_equal(master.forward_kinematics(q), master.forward_kinematics(np.array(q)))
    np.testing.assert_array_equal(master.body_jacobian(tuple(q)), master.body_jacobian(np.array(q)))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_inf_joints_raise(bad):
    q = np.zeros(6)
    q[3] = bad
    for fn in (master.forward_kinematics, master.body_jacobian, master.link_poses):
        with pytest.raises(ValueError, match="finite"):
            fn(q)
    with pytest.raises(ValueError, match="finite"):
        master.forward_kinematics(np.stack([np.zeros(6), q]))


def test_wrong_joint_count_raises():
    with pytest.raises(ValueError):
        master.forward_kinematics([0.0] * 5)
    with pytest.raises(AssertionError, match="shape should be"):
        master.forward_kinematics(np.zeros((3, 5)))


def test_joint_limits_raise_workspace_error_naming_the_joint():
    master.check_joint_limits(np.zeros(6))
    q = np.zeros(6)
    q[2] = 0.2
    with pytest.raises(WorkspaceError) as err:
        master.check_joint_limits(q)
    assert err.value.limit == "m2_m" and err.value.value == 0.2


def test_roll_joint_turns_about_the_stylus_axis():
    # m5 is the actuated roll: turning it leaves the handle point and the stylus axis (y) where they are.
    assert master.ACTUATED_JOINTS == (0, 1, 2, 5)
    q = random_q(1, seed=6)[0]
    T0 = master.forward_kinematics(q)
    for roll in (-2.0, 0.7, 3.0):
        T = master.forward_kinematics(np.r_[q[:5], roll])
        np.testing.assert_allclose(T[:3, 3], T0[:3, 3], atol=1e-15)
        np.testing.assert_allclose(T[:3, 1], T0[:3, 1], atol=1e-15)


def test_link_poses_end_in_the_stylus_frame_and_hold_the_wrist_centre():
    g = master.MasterGeometry()
    for q in random_q(20, seed=7):
        poses = master.link_poses(q, g)
        assert tuple(poses) == master.LINK_NAMES
        np.testing.assert_allclose(poses["stylus"], master.forward_kinematics(q, g), atol=1e-15)
        centre = poses["arm"] @ np.array([0, 0, g.h_m, 1.0])
        for name in ("wrist", "fork"):
            np.testing.assert_allclose(poses[name][:, 3], centre, atol=1e-15)
        np.testing.assert_allclose(poses["stylus"] @ np.array([0, g.w_m, 0, 1.0]), centre, atol=1e-15)
        np.testing.assert_allclose(poses["gimbal"][:3, 2], poses["arm"][:3, 2], atol=1e-15)


def test_float_path_equals_the_batched_arrays():
    q = random_q(300, seed=8)
    for geometry in GEOMETRIES:
        Tg, Jg = master.forward_kinematics_and_jacobian(q, geometry)
        for i, qi in enumerate(q.tolist()):
            R, p, columns = master.pose_and_jacobian_floats(qi, geometry)
            assert all(type(x) is float for x in (*R, *p, *(v for c in columns for v in c)))
            np.testing.assert_allclose(master.pose_matrix(R, p), Tg[i], rtol=0, atol=1e-15)
            np.testing.assert_allclose(master.jacobian_matrix(columns), Jg[i], rtol=0, atol=1e-15)


def test_float_path_rejects_bad_joints():
    with pytest.raises(ValueError, match="finite"):
        master.pose_and_jacobian_floats([0.0, 0.0, math.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="6"):
        master.pose_and_jacobian_floats([0.0] * 5)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_jacobian_products_in_floats_equal_the_array_products(geometry):
    """The float products skip the Jacobian's structural zeros: with the arrays they must agree anyway."""
    rng = np.random.default_rng(9)
    for qi in random_q(300, seed=10):
        _, _, columns = master.pose_and_jacobian_floats(qi.tolist(), geometry)
        J = master.jacobian_matrix(columns)
        qd, F = rng.normal(0, 1, 6), rng.normal(0, 5, 6)
        mass, inertia, diagonal = rng.uniform(0.01, 1.0), rng.uniform(1e-5, 1e-3), rng.uniform(0, 1, 6)
        np.testing.assert_allclose(
            master_jacobian.body_twist_floats(columns, qd.tolist()), J @ qd, atol=1e-14
        )
        np.testing.assert_allclose(
            master_jacobian.joint_torque_floats(columns, F.tolist()), J.T @ F, atol=1e-13
        )
        M = np.diag(diagonal) + J.T @ np.diag([mass] * 3 + [inertia] * 3) @ J
        lower = master_jacobian.reflected_inertia_floats(columns, mass, inertia, diagonal.tolist())
        np.testing.assert_allclose(lower, M[np.tril_indices(6)], rtol=1e-14, atol=1e-15)
