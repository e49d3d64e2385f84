"""Master-to-slave mapping: spatial consistency through the camera, scaling, clutch without jump."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from console.teleop import mapping as mp

RIGHT_IN_VIEW = np.array([1.0, 0.0, 0.0])  # image x axis


def rot(seed: int) -> np.ndarray:
    return Rotation.random(random_state=seed).as_matrix()


@settings(max_examples=30, deadline=None)
@given(cam=st.integers(0, 10_000), view=st.integers(0, 10_000), axis=st.integers(0, 2))
def test_handle_motion_in_the_view_moves_the_tool_the_same_way_in_the_image(cam, view, axis):
    """Spatial consistency: whatever the scope's pose, a handle displacement along a view axis moves the
    tool along the same camera axis (right stays right, up stays up), scaled by 1/3."""
    R_slave_cam, R_view_master = rot(cam), rot(view)
    m = mp.Mapping(mp.registration(R_slave_cam, R_view_master))
    e = np.eye(3)[axis]
    dp_master = R_view_master.T @ e * 0.03  # 3 cm along the view axis, in master coordinates
    st0 = mp.engage(np.zeros(3), np.eye(3), np.zeros(3), np.eye(3))
    p_slave, _ = mp.slave_command(m, st0, dp_master, np.eye(3))
    np.testing.assert_allclose(R_slave_cam.T @ p_slave, e * 0.01, atol=1e-12)


def test_handle_rotation_turns_the_tool_about_the_same_view_axis():
    R_slave_cam, R_view_master = rot(1), rot(2)
    m = mp.Mapping(mp.registration(R_slave_cam, R_view_master))
    R_tool0 = rot(3)
    st0 = mp.engage(np.zeros(3), np.eye(3), np.zeros(3), R_tool0)
    turn_view = Rotation.from_rotvec([0, 0, 0.3]).as_matrix()  # about the viewing axis
    R_handle = R_view_master.T @ turn_view @ R_view_master
    _, R_tool = mp.slave_command(m, st0, np.zeros(3), R_handle)
    turn_cam = R_slave_cam.T @ R_tool @ R_tool0.T @ R_slave_cam
    np.testing.assert_allclose(turn_cam, turn_view, atol=1e-12)


def test_default_scaling_is_one_third_down_and_forces_three_times_up():
    """Motion 1:3 down, force 3:1 up: the operator feels the tissue's own stiffness, F_m/x_m = F_s/x_s."""
    m = mp.Mapping(np.eye(3))
    assert m.motion_scale == pytest.approx(1 / 3) and m.k_force == pytest.approx(3.0)
    dx_master = np.array([0.03, 0.0, 0.0])
    k_tissue = 500.0
    dx_slave = mp.velocity_to_slave(m, dx_master)  # linear: displacement maps like velocity
    f_master = mp.force_to_master(m, k_tissue * dx_slave)
    np.testing.assert_allclose(f_master / dx_master[0], [k_tissue, 0, 0])
    passive = mp.Mapping(np.eye(3), motion_scale=0.25, force_scale=0.25)
    p_in = mp.force_to_master(passive, [1.0, 2.0, 3.0]) @ np.array([1.0, 1.0, 1.0])
    p_out = np.array([1.0, 2.0, 3.0]) @ mp.velocity_to_slave(passive, [1.0, 1.0, 1.0])
    assert p_in == pytest.approx(p_out), "force_scale = motion_scale preserves power"


def test_clutch_holds_the_slave_and_release_re_anchors_without_a_jump():
    m = mp.Mapping(mp.registration(rot(4), rot(5)))
    R0 = np.eye(3)
    st0 = mp.engage([0.1, 0.0, 0.0], R0, [0.0, 0.0, 0.05], R0)
    path = [np.array([0.1 + 0.001 * k, 0.0005 * k, 0.0]) for k in range(40)]
    out = []
    st1 = st0
    for k, p in enumerate(path):
        if k == 10:
            st1 = mp.press(m, st1, p, R0)
        if k == 25:
            st1 = mp.release(m, st1, p, R0)
        out.append(mp.slave_command(m, st1, p, R0)[0])
        np.testing.assert_allclose(
            mp.force_to_master(m, [1.0, 0, 0], clutched=st1.clutched) == 0, st1.clutched
        )
    out = np.array(out)
    np.testing.assert_allclose(out[10:26], np.broadcast_to(out[10], (16, 3)), atol=1e-15)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert steps.max() <= np.linalg.norm(path[1] - path[0]) / 3 + 1e-12, "no jump at press or release"
    # After release the tool follows the handle's motion relative to where it was re-anchored.
    np.testing.assert_allclose(out[39] - out[25], m.motion_scale * m.R_slave_master @ (path[39] - path[25]))


def test_clutch_works_on_a_batch_of_handles():
    m = mp.Mapping(np.eye(3))
    st0 = mp.engage(np.zeros((4, 3)), np.broadcast_to(np.eye(3), (4, 3, 3)), np.ones((4, 3)), np.eye(3))
    p, R = mp.slave_command(m, st0, np.full((4, 3), 0.3), np.broadcast_to(np.eye(3), (4, 3, 3)))
    assert p.shape == (4, 3) and R.shape == (4, 3, 3)
    np.testing.assert_allclose(p, 1.1)


def test_registration_must_be_a_rotation():
    with pytest.raises(ValueError, match="rotation"):
        mp.Mapping(np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="proper rotation"):
        mp.Mapping(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="positive"):
        mp.Mapping(np.eye(3), motion_scale=0.0)


@given(st.integers(0, 10_000), st.floats(0.1, 3.0), st.booleans())
@settings(max_examples=100, deadline=None)
def test_affine_command_equals_slave_command(seed, scale, clutched):
    rng = np.random.default_rng(seed)
    m = mp.Mapping(rot(seed), motion_scale=scale)
    state = mp.engage(rng.normal(size=3), rot(seed + 1), rng.normal(size=3), rot(seed + 2))
    p_m, R_m = rng.normal(size=3), rot(seed + 3)
    if clutched:
        state = mp.press(m, state, p_m, R_m)
    p_m, R_m = p_m + rng.normal(size=3), rot(seed + 4)
    p, R = mp.slave_command(m, state, p_m, R_m)
    # The mapping by its definition: displacement and rotation since the anchors, in the slave frame.
    r = m.R_slave_master
    if clutched:
        p_ref, R_ref = state.p_slave_anchor, state.R_slave_anchor
    else:
        p_ref = state.p_slave_anchor + scale * r @ (p_m - state.p_master_anchor)
        R_ref = r @ R_m @ state.R_master_anchor.T @ r.T @ state.R_slave_anchor
    assert np.allclose(p, p_ref, atol=1e-12) and np.allclose(R, R_ref, atol=1e-12)
    p2, R2 = mp.apply_affine(mp.affine_command(m, state), p_m, R_m)
    assert np.array_equal(p2, p) and np.array_equal(R2, R)


def test_the_compiled_affine_rows_give_the_bits_of_their_python_source():
    """The loop's mapping (compiled) and its Python source agree to the bit, clutched or not, and match the
    matrix form of slave_command."""
    rng = np.random.default_rng(3)
    for seed in range(300):
        m = mp.Mapping(rot(seed), motion_scale=float(rng.uniform(0.1, 3.0)))
        state = mp.engage(rng.normal(size=3), rot(seed + 1), rng.normal(size=3), rot(seed + 2))
        if seed % 5 == 0:
            state = mp.press(m, state, rng.normal(size=3), rot(seed + 3))
        k = mp.affine_floats(mp.affine_command(m, state))
        x = np.zeros(40)
        R_m, p_m, v_m = rot(seed + 4), rng.normal(size=3), rng.normal(size=3)
        x[7:19] = np.column_stack([R_m, p_m]).ravel()
        x[25:28] = v_m
        got = mp._affine_rows(k, x, 7, 25)
        want = mp.affine_rows(k, x, 7, 25)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        p_ref, R_ref = mp.slave_command(m, state, p_m, R_m)
        assert np.allclose(got[:3], p_ref, atol=1e-12)
        assert np.allclose(got[6:].reshape(3, 3), R_ref, atol=1e-12)
        v_ref = np.zeros(3) if state.clutched else mp.velocity_to_slave(m, v_m)
        assert np.allclose(got[3:6], v_ref, atol=1e-12)


def test_batches_broadcast_as_the_mapping_law_written_in_numpy_would():
    """Mappings, handle positions and handle rotations each may carry their own batch: the position's
    batch comes from the positions and the registration, the rotation's from the rotations and the
    registration, each matching the law written out."""
    rng = np.random.default_rng(5)
    home = mp.engage(np.zeros(3), np.eye(3), np.zeros(3), np.eye(3))
    cases = [
        (mp.Mapping(np.stack([rot(1), rot(2)])), rng.normal(size=3), rot(3)),  # a batch of mappings
        (mp.Mapping(rot(4)), rng.normal(size=(4, 3)), rot(5)),  # positions batched, one rotation
        (mp.Mapping(rot(6)), rng.normal(size=(4, 3)), np.stack([rot(7), rot(8), rot(9)])),  # own batches
    ]
    for m, p_m, R_m in cases:
        p, R = mp.slave_command(m, home, p_m, R_m)
        r = m.R_slave_master
        want_p = m.motion_scale * np.einsum("...ij,...j->...i", r, p_m)
        want_R = r @ R_m @ np.swapaxes(r, -1, -2)
        assert p.shape == want_p.shape and R.shape == want_R.shape
        assert np.allclose(p, want_p, atol=1e-12) and np.allclose(R, want_R, atol=1e-12)
