"""SE(3) helpers: closed forms against matrix exponentials, Modern Robotics and scipy."""

import modern_robotics as mr
import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from console.kinematics import se3

finite = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(float, 3, elements=finite)
twist = arrays(float, 6, elements=finite)


def random_pose(rng, n=None):
    shape = () if n is None else (n,)
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[..., :3, 3] = rng.normal(size=(*shape, 3))
    T[..., 3, 3] = 1.0
    return T


@settings(max_examples=60, deadline=None)
@given(vec3)
def test_hat_is_cross_product_and_vee_inverts_it(w):
    x = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(se3.hat(w) @ x, np.cross(w, x), atol=1e-12)
    np.testing.assert_array_equal(se3.vee(se3.hat(w)), w)


@settings(max_examples=60, deadline=None)
@given(twist)
def test_twist_vee_inverts_twist_hat(xi):
    np.testing.assert_array_equal(se3.twist_vee(se3.twist_hat(xi)), xi)


@settings(max_examples=60, deadline=None)
@given(twist, st.floats(-3.0, 3.0))
def test_exp_twist_equals_matrix_exponential(xi, theta):
    expected = scipy.linalg.expm(se3.twist_hat(xi) * theta)
    np.testing.assert_allclose(se3.exp_twist(xi, theta), expected, atol=1e-9 * (1 + np.abs(expected).max()))


@settings(max_examples=60, deadline=None)
@given(twist)
def test_exp_twist_equals_modern_robotics_matrixexp6(xi):
    # MatrixExp6 takes the se(3) matrix; its VecTose3 expects (omega, v): convert with the one function.
    # MR treats |omega| < 1e-6 as zero (its NearZero), an approximation of its own: compare away from it.
    assume(np.linalg.norm(xi[3:]) == 0 or np.linalg.norm(xi[3:]) > 1e-4)
    expected = mr.MatrixExp6(mr.VecTose3(se3.swap_twist_order(xi)))
    np.testing.assert_allclose(se3.exp_twist(xi), expected, atol=1e-9 * (1 + np.abs(expected).max()))


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-8, 1e-5, 0.99e-4, 1.01e-4, 1e-3])
def test_exp_twist_is_accurate_at_small_angles(angle):
    xi = np.array([0.1, -0.2, 0.3, 0.6, 0.0, 0.8])
    expected = scipy.linalg.expm(se3.twist_hat(xi) * angle)
    np.testing.assert_allclose(se3.exp_twist(xi, angle), expected, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(twist)
def test_exp_twist_is_a_rigid_transform(xi):
    T = se3.exp_twist(xi)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_exp_twist_of_pure_translation_translates():
    np.testing.assert_allclose(se3.exp_twist(np.array([1.0, 2.0, 3.0, 0, 0, 0]), 0.5)[:3, 3], [0.5, 1.0, 1.5])


def test_inverse_composes_to_identity():
    T = random_pose(np.random.default_rng(0), 50)
    np.testing.assert_allclose(se3.inverse(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(twist)
def test_adjoint_conjugates_twists(xi):
    T = random_pose(np.random.default_rng(1))
    lhs = T @ se3.exp_twist(xi) @ se3.inverse(T)
    np.testing.assert_allclose(lhs, se3.exp_twist(se3.adjoint(T) @ xi), atol=1e-8 * (1 + np.abs(lhs).max()))


def test_adjoint_equals_modern_robotics_adjoint_in_its_order():
    T = random_pose(np.random.default_rng(2))
    ad_mr = se3.swap_twist_order(se3.swap_twist_order(mr.Adjoint(T), axis=-1), axis=-2)
    np.testing.assert_allclose(se3.adjoint(T), ad_mr, atol=1e-14)


def test_swap_twist_order_is_its_own_inverse_and_puts_omega_first():
    xi = np.arange(6.0)
    np.testing.assert_array_equal(se3.swap_twist_order(xi), [3, 4, 5, 0, 1, 2])
    np.testing.assert_array_equal(se3.swap_twist_order(se3.swap_twist_order(xi)), xi)
    J = np.arange(36.0).reshape(6, 6)
    np.testing.assert_array_equal(se3.swap_twist_order(J, axis=0)[:3], J[3:])


def test_quaternion_round_trip_and_matches_scipy_scalar_first():
    R = Rotation.random(500, random_state=3)
    q = se3.matrix_to_quaternion_wxyz(R.as_matrix())
    expected = R.as_quat(scalar_first=True)
    expected *= np.sign(expected[:, :1] + (expected[:, :1] == 0))
    np.testing.assert_allclose(q, expected, atol=1e-12)
    np.testing.assert_allclose(se3.quaternion_wxyz_to_matrix(q), R.as_matrix(), atol=1e-12)
    assert np.all(q[:, 0] >= 0)


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -1, 1)])
def test_quaternion_is_stable_at_half_turns(axis):
    R = Rotation.from_rotvec(np.pi * np.array(axis) / np.linalg.norm(axis)).as_matrix()
    np.testing.assert_allclose(se3.quaternion_wxyz_to_matrix(se3.matrix_to_quaternion_wxyz(R)), R, atol=1e-12)


def test_pose_to_wxyz_xyz_layout():
    T = random_pose(np.random.default_rng(4))
    v = se3.pose_to_wxyz_xyz(T)
    assert v.shape == (7,)
    np.testing.assert_allclose(v[4:], T[:3, 3])


def test_batched_helpers_equal_per_item():
    rng = np.random.default_rng(5)
    xi = rng.normal(size=(3, 4, 6))
    T = se3.exp_twist(xi)
    assert T.shape == (3, 4, 4, 4)
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(T[i, j], se3.exp_twist(xi[i, j]))
            np.testing.assert_array_equal(se3.adjoint(T)[i, j], se3.adjoint(T[i, j]))


@settings(max_examples=20, deadline=None)
@given(st.sampled_from([se3.hat, se3.twist_hat, se3.exp_twist, se3.inverse, se3.matrix_to_quaternion_wxyz]))
def test_wrong_shapes_fail_loudly(fn):
    with pytest.raises(AssertionError, match="shape should be"):
        fn(np.zeros((2, 5)))


def test_single_rotation_float_paths_equal_the_batched_paths():
    """One rotation vector or quaternion takes a float path; a batch of one the array path."""
    rng = np.random.default_rng(19)
    scales = [1e-9, 1e-5, 0.99e-4, 1.01e-4, 1e-2, 1.0, 3.0]
    for _ in range(300):
        w = rng.normal(size=3) * rng.choice(scales)
        np.testing.assert_allclose(se3.exp_so3(w), se3.exp_so3(w[None])[0], rtol=0, atol=1e-15)
        q = rng.normal(size=4) * rng.choice([1e-3, 1.0, 10.0])
        R = se3.quaternion_wxyz_to_matrix(q)
        assert R.shape == (3, 3)
        np.testing.assert_allclose(R, se3.quaternion_wxyz_to_matrix(q[None])[0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(se3.exp_so3(np.zeros(3)), np.eye(3))
