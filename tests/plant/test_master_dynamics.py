"""Master device in joint space: free decay, saturation, actuated-only torque, gravity, stops, J^T F."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from console.plant import master
from console.plant._spd6 import solve_spd6
from console.plant.master import MasterInputs, MasterParams

DT = 1e-3
FREE = MasterParams(gravity=None)
Z6 = np.zeros(6)


def _run(params, state, n, tau_h=Z6, tau_m=Z6, added=None):
    out = None
    for _ in range(n):
        state, out = master.step(params, state, MasterInputs(tau_h, tau_m, added), DT)
    return state, out


def test_free_response_decays_with_the_damping_time_constant():
    v0 = np.array([0.3, -0.2, 0.05, 1.0, -1.0, 2.0])
    state = master.MasterState(np.zeros(6), v0)
    tau = np.array(FREE.inertia_si) / np.array(FREE.damping_si)
    for i, t in enumerate(tau):
        n = round(t / DT)
        s, _ = _run(FREE, state, n)
        assert s.qd_si[i] == pytest.approx(v0[i] * math.exp(-n * DT / t), rel=1e-9)
        assert s.qd_si[i] == pytest.approx(v0[i] / math.e, rel=0.01)


def test_free_response_coasts_towards_velocity_times_time_constant():
    v0 = np.array([0.1, 0.1, 0.01, 0.1, 0.1, 0.1])
    n = 600
    state, _ = _run(FREE, master.MasterState(np.zeros(6), v0), n)
    tau = np.array(FREE.inertia_si) / np.array(FREE.damping_si)
    assert state.q_si == pytest.approx(v0 * tau * (1 - np.exp(-n * DT / tau)), rel=1e-9)


def test_constant_torque_reaches_the_terminal_velocity():
    tau_m = np.array([1e-3, 1e-3, 1e-2, 0.0, 0.0, 1e-5])
    state, _ = _run(FREE, master.init(FREE), 2500, tau_m=tau_m)
    mask = master.actuated_mask(FREE.actuated_joints, 6)
    expected = np.where(mask, tau_m / np.array(FREE.damping_si), 0.0)
    assert state.qd_si == pytest.approx(expected, rel=1e-3, abs=1e-12)


def test_motor_saturation_is_respected_and_flagged():
    huge = np.full(6, 100.0)
    _, out = _run(FREE, master.init(FREE), 1, tau_m=huge)
    mask = master.actuated_mask(FREE.actuated_joints, 6)
    limit = np.array(FREE.torque_limit_si)
    assert np.all(np.abs(out.tau_motor_si) <= limit)
    assert np.array_equal(out.saturated, mask)
    assert out.tau_motor_si[mask] == pytest.approx(limit[mask])


def test_only_actuated_joints_get_motor_torque():
    tau_m = np.full(6, 0.01)
    state, out = _run(FREE, master.init(FREE), 50, tau_m=tau_m)
    passive = ~master.actuated_mask(FREE.actuated_joints, 6)
    assert np.all(out.tau_motor_si[passive] == 0.0)
    assert np.all(state.q_si[passive] == 0.0) and np.all(state.q_si[~passive] > 0)


def test_default_actuated_joints_follow_the_kinematics_module():
    kin = pytest.importorskip("console.kinematics.master")
    assert MasterParams().actuated_joints == tuple(kin.ACTUATED_JOINTS)
    assert len(MasterParams().actuated_joints) == 4


def _potential(g, q):
    """V(q) of ArmGravity, written independently of gravity_torque."""
    s0, c0, s1, c1 = math.sin(q[0]), math.cos(q[0]), math.sin(q[1]), math.cos(q[1])
    u = np.array([-c1 * s0, -s1, c0 * c1])
    moment = g.arm_moment_kg_m + g.slider_mass_kg * (g.slider_com_m + q[2])
    return -moment * float(np.dot(g.gravity_m_per_s2, u))


@given(hnp.arrays(float, 6, elements=st.floats(-0.4, 0.4)))
def test_gravity_torque_is_minus_the_gradient_of_the_potential(q):
    g = master.ArmGravity()
    tau = master.gravity_torque(g, q)
    for i in range(3):
        e = np.zeros(6)
        e[i] = 1e-6
        fd = -(_potential(g, q + e) - _potential(g, q - e)) / 2e-6
        assert tau[i] == pytest.approx(fd, abs=1e-7)
    assert np.all(tau[3:] == 0.0)


def test_gravity_shaft_direction_matches_forward_kinematics():
    kin = pytest.importorskip("console.kinematics.master")
    geometry = kin.MasterGeometry(h_m=0.17, w_m=0.0)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-0.4, 0.4, (20, 6)):
        q[2] *= 0.1
        p = kin.forward_kinematics(q, geometry)[:3, 3]
        u = p / (geometry.h_m + q[2])
        g = master.ArmGravity(gravity_m_per_s2=(0.0, 0.0, -1.0), arm_moment_kg_m=0.0, slider_mass_kg=1.0)
        assert master.gravity_torque(g, q)[2] == pytest.approx(-u[2])


def test_gravity_compensation_holds_the_arm_still():
    q0 = np.array([0.2, -0.15, 0.02, 0.0, 0.0, 0.0])
    params = MasterParams()
    state, _ = _run(params, master.init(params, q0), 2000)
    assert state.q_si == pytest.approx(q0, abs=1e-12)


def test_without_compensation_the_upright_shaft_falls():
    q0 = np.array([0.2, -0.15, 0.02, 0.0, 0.0, 0.0])
    params = MasterParams(gravity_compensation_gain=0.0)
    state, _ = _run(params, master.init(params, q0), 500)
    assert state.q_si[0] > q0[0] and state.q_si[1] < q0[1] and state.q_si[2] < q0[2]


def test_soft_stop_holds_a_pushing_joint_just_beyond_its_limit():
    tau_m = np.array([0.5, 0, 0, 0, 0, 0])
    state, out = _run(FREE, master.init(FREE), 3000, tau_m=tau_m)
    expected = FREE.q_max_si[0] + 0.5 / FREE.stop_stiffness_si[0]
    assert state.q_si[0] == pytest.approx(expected, rel=1e-3)
    assert out.tau_stop_si[0] == pytest.approx(-0.5, rel=1e-3)


@settings(max_examples=50)
@given(
    hnp.arrays(float, 6, elements=st.floats(-4, 4)),
    hnp.arrays(float, 6, elements=st.floats(-10, 10)),
)
def test_soft_stop_only_pushes_back_towards_the_range(q, qd):
    tau = master.soft_stop_torque(FREE, q, qd)
    lo, hi = np.array(FREE.q_min_si), np.array(FREE.q_max_si)
    assert np.all(tau[q > hi] <= 0) and np.all(tau[q < lo] >= 0)
    inside = (q >= lo) & (q <= hi)
    assert np.all(tau[inside] == 0)


def test_added_inertia_slows_the_decay_accordingly():
    added = np.diag([4.3e-3, 0, 0.15, 0, 0, 0])
    v0 = np.array([0.2, 0, 0.02, 0, 0, 0])
    tau = (np.array(FREE.inertia_si) + np.diag(added)) / np.array(FREE.damping_si)
    n = round(tau[0] / DT)
    state, _ = _run(FREE, master.MasterState(np.zeros(6), v0), n, added=added)
    assert state.qd_si[0] == pytest.approx(v0[0] / math.e, rel=0.01)


def test_batched_master_equals_per_item_with_a_parameter_sweep():
    rng = np.random.default_rng(1)
    n_batch = 7
    inertia = np.array(FREE.inertia_si) * rng.uniform(0.5, 2.0, (n_batch, 6))
    params = dataclasses.replace(MasterParams(), inertia_si=inertia)
    q0 = rng.uniform(-0.3, 0.3, (n_batch, 6))
    batch = master.init(params, q0)
    singles = [master.init(dataclasses.replace(params, inertia_si=inertia[i]), q0[i]) for i in range(n_batch)]
    for _ in range(30):
        tau_h = rng.normal(0, 0.05, (n_batch, 6))
        tau_m = rng.normal(0, 1.0, (n_batch, 6))
        batch, out = master.step(params, batch, MasterInputs(tau_h, tau_m), DT)
        for i in range(n_batch):
            p_i = dataclasses.replace(params, inertia_si=inertia[i])
            singles[i], o = master.step(p_i, singles[i], MasterInputs(tau_h[i], tau_m[i]), DT)
            np.testing.assert_allclose(batch.q_si[i], singles[i].q_si, rtol=0, atol=1e-15)
            np.testing.assert_array_equal(out.saturated[i], o.saturated)


# --- J^T F helper ---------------------------------------------------------------------------------------

LIMIT = np.array(MasterParams().torque_limit_si)
ACT = (0, 1, 2, 5)


@given(
    hnp.arrays(float, (6, 6), elements=st.floats(-1, 1)), hnp.arrays(float, 6, elements=st.floats(-0.5, 0.5))
)
def test_joint_torque_is_j_transpose_f_on_actuated_joints(J, F):
    res = master.wrench_to_joint_torque(J, F, ACT, np.full(6, np.inf))
    mask = master.actuated_mask(ACT, 6)
    np.testing.assert_allclose(res.requested_si, J.T @ F, atol=1e-12)
    np.testing.assert_allclose(res.tau_si[mask], (J.T @ F)[mask], atol=1e-12)
    assert np.all(res.tau_si[~mask] == 0) and not res.saturated.any()


@given(
    hnp.arrays(float, (6, 6), elements=st.floats(-1, 1)), hnp.arrays(float, 6, elements=st.floats(-50, 50))
)
def test_clipped_joint_torque_respects_limits_and_flags_exactly_the_clipped(J, F):
    res = master.wrench_to_joint_torque(J, F, ACT, LIMIT)
    assert np.all(np.abs(res.tau_si) <= LIMIT)
    mask = master.actuated_mask(ACT, 6)
    np.testing.assert_array_equal(res.saturated, mask & (np.abs(res.requested_si) > LIMIT))


@settings(deadline=None)
@given(
    hnp.arrays(float, (6, 6), elements=st.floats(-1, 1)), hnp.arrays(float, 6, elements=st.floats(-50, 50))
)
def test_scaled_joint_torque_keeps_the_direction(J, F):
    res = master.wrench_to_joint_torque(J, F, ACT, LIMIT, mode="scale")
    mask = master.actuated_mask(ACT, 6)
    assert np.all(np.abs(res.tau_si) <= LIMIT * (1 + 1e-12))
    wanted = np.where(mask, res.requested_si, 0.0)
    # tau is a non-negative multiple of the masked request
    cross = np.outer(res.tau_si, wanted) - np.outer(wanted, res.tau_si)
    assert np.allclose(cross, 0.0, atol=1e-9 * (1 + np.abs(wanted).max() ** 2))
    assert np.dot(res.tau_si, wanted) >= -1e-12


def test_joint_torque_with_the_master_jacobian_does_the_same_work_as_the_wrench():
    kin = pytest.importorskip("console.kinematics.master")
    rng = np.random.default_rng(2)
    q = rng.uniform(-0.3, 0.3, (10, 6))
    J = kin.body_jacobian(q)
    F = rng.normal(0, 1, (10, 6))
    qd = rng.normal(0, 1, (10, 6))
    res = master.wrench_to_joint_torque(J, F, tuple(range(6)), np.full(6, np.inf))
    twist = np.einsum("bij,bj->bi", J, qd)
    np.testing.assert_allclose(np.sum(res.tau_si * qd, axis=1), np.sum(F * twist, axis=1), atol=1e-12)


def test_batched_joint_torque_equals_per_item():
    rng = np.random.default_rng(4)
    J = rng.normal(0, 1, (9, 6, 6))
    F = rng.normal(0, 5, (9, 6))
    for mode in ("clip", "scale"):
        batch = master.wrench_to_joint_torque(J, F, ACT, LIMIT, mode=mode)
        for i in range(9):
            one = master.wrench_to_joint_torque(J[i], F[i], ACT, LIMIT, mode=mode)
            np.testing.assert_allclose(batch.tau_si[i], one.tau_si, atol=1e-15)
            np.testing.assert_array_equal(batch.saturated[i], one.saturated)


def test_joint_torque_rejects_bad_shapes_and_modes():
    with pytest.raises(ValueError, match="Shape"):
        master.wrench_to_joint_torque(np.zeros((5, 6)), np.zeros(6), ACT, LIMIT)
    with pytest.raises(ValueError, match="mode"):
        master.wrench_to_joint_torque(np.zeros((6, 6)), np.zeros(6), ACT, LIMIT, mode="round")
    with pytest.raises(ValueError, match="out of range"):
        master.wrench_to_joint_torque(np.zeros((6, 6)), np.zeros(6), (0, 6), LIMIT)


# --- the 6 x 6 solve of the loop's step ------------------------------------------------------------------


def _lower(A):
    return [float(A[i, j]) for i in range(6) for j in range(i + 1)]


@settings(max_examples=200)
@given(
    hnp.arrays(float, (6, 6), elements=st.floats(-1, 1)),
    hnp.arrays(float, 6, elements=st.floats(0.01, 1)),
    hnp.arrays(float, 6, elements=st.floats(-10, 10, allow_subnormal=False)),
)
def test_spd6_solve_equals_numpy_solve(X, diag, b):
    A = X @ X.T + np.diag(diag)
    x = np.array(solve_spd6(_lower(A), b.tolist()))
    ref = np.linalg.solve(A, b)
    # Two backward-stable solvers differ by up to ~cond(A) eps |x|: hypothesis finds matrices with
    # cond ~ 1e3, where a fixed 1e-12 relative tolerance fails on the last bits.
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-14 * np.linalg.cond(A) * np.abs(ref).max() + 1e-300)
    np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-13 * np.abs(A).max() * np.abs(x).max() * 6)


def test_spd6_solve_refuses_a_matrix_that_is_not_positive_definite():
    assert solve_spd6(_lower(np.diag([1.0, 1, 1, 1, 1, 0])), [1.0] * 6) is None
    assert solve_spd6(_lower(np.diag([1.0, -1, 1, 1, 1, 1])), [1.0] * 6) is None
    assert solve_spd6(_lower(np.full((6, 6), np.nan)), [1.0] * 6) is None
