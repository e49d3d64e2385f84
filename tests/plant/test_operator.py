"""Operator model: intended-trajectory generators and the hand impedance coupled to a device."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from console.plant import operator, tissue
from console.plant.operator import CoupledInputs, CoupledState, OperatorParams

DT = 1e-3
HAND = OperatorParams()
DEVICE_MASS, DEVICE_DAMPING = 0.15, 0.5  # master apparent mass and damping at the handle


def _simulate(traj_fn, seconds, x0, external=None, params=HAND):
    state = CoupledState(np.array(x0, dtype=float), np.zeros(len(x0)))
    xs, fs = [], []
    for k in range(int(seconds / DT)):
        intended = traj_fn(np.array(k * DT))
        force = np.zeros(len(x0)) if external is None else external(state)
        state, out = operator.coupled_step(
            params, state, CoupledInputs(intended, force, DEVICE_MASS, DEVICE_DAMPING), DT
        )
        xs.append(state.x_m)
        fs.append(out.hand_force_n)
    return np.array(xs), np.array(fs), state


def _fd_check(traj_fn, t):
    h = 1e-6
    a, b, c = traj_fn(t - h), traj_fn(t), traj_fn(t + h)
    np.testing.assert_allclose((c.x_m - a.x_m) / (2 * h), b.v_m_per_s, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose((c.v_m_per_s - a.v_m_per_s) / (2 * h), b.a_m_per_s2, rtol=1e-5, atol=1e-5)


X0, X1 = np.array([0.0, 0.01, -0.02]), np.array([0.04, -0.02, 0.01])


def test_minimum_jerk_peak_speed_is_1_875_times_mean_speed():
    traj = operator.minimum_jerk(np.array(0.5), X0, X1, 1.0)
    np.testing.assert_allclose(traj.v_m_per_s, 1.875 * (X1 - X0))
    np.testing.assert_allclose(traj.x_m, 0.5 * (X0 + X1))
    np.testing.assert_allclose(traj.a_m_per_s2, 0.0, atol=1e-15)


def test_minimum_jerk_starts_and_ends_at_rest():
    t = np.array([-1.0, 0.0, 2.0, 3.0])
    traj = operator.minimum_jerk(t, X0, X1, 2.0)
    np.testing.assert_allclose(traj.x_m, [X0, X0, X1, X1])
    np.testing.assert_array_equal(traj.v_m_per_s, 0.0)
    np.testing.assert_array_equal(traj.a_m_per_s2, 0.0)


@pytest.mark.parametrize(
    "traj_fn",
    [
        lambda t: operator.minimum_jerk(t, X0, X1, 0.8, t0_s=0.1),
        lambda t: operator.sinusoid(t, X0, np.array([0.01, 0.0, 0.02]), 1.5, 0.3),
        lambda t: operator.approach(t, X0, np.array([0.0, 0.0, 1.0]), 0.02, t0_s=0.1, travel_m=0.5),
        lambda t: operator.hold(t, X1),
    ],
    ids=["minimum_jerk", "sinusoid", "approach", "hold"],
)
@given(st.floats(0.15, 0.85))
def test_trajectory_velocity_and_acceleration_are_the_derivatives(traj_fn, t):
    _fd_check(traj_fn, np.array(t))


def test_trajectories_vectorize_over_time():
    t = np.linspace(0, 1, 7)
    traj = operator.sinusoid(t, X0, np.array([0.01, 0.02, 0.0]), 2.0)
    assert traj.x_m.shape == (7, 3)
    for i, ti in enumerate(t):
        np.testing.assert_array_equal(
            traj.x_m[i], operator.sinusoid(ti, X0, np.array([0.01, 0.02, 0.0]), 2.0).x_m
        )


def test_approach_moves_at_its_speed_then_stops_after_its_travel():
    d = np.array([0.0, 0.0, 2.0])
    traj = operator.approach(np.array([0.0, 1.0, 2.0, 5.0]), X0, d, 0.01, t0_s=1.0, travel_m=0.02)
    np.testing.assert_allclose(traj.x_m[:, 2] - X0[2], [0.0, 0.0, 0.01, 0.02])
    np.testing.assert_allclose(traj.v_m_per_s[:, 2], [0.0, 0.0, 0.01, 0.0])


def test_operator_tracks_a_minimum_jerk_reach_in_free_space():
    def traj(t):
        return operator.minimum_jerk(t, X0, X1, 1.0, t0_s=0.1)

    xs, _, state = _simulate(traj, 2.0, X0)
    t = np.arange(1, len(xs) + 1) * DT
    err = np.linalg.norm(xs - traj(t).x_m, axis=1)
    assert err.max() < 0.05 * np.linalg.norm(X1 - X0)
    np.testing.assert_allclose(state.x_m, X1, atol=1e-4)


def test_operator_tracks_a_1_hz_sinusoid_with_small_lag():
    amp = np.array([0.02, 0.0, 0.0])

    def traj(t):
        return operator.sinusoid(t, np.zeros(3), amp, 1.0)

    xs, _, _ = _simulate(traj, 4.0, np.zeros(3))
    late = xs[2000:, 0]
    assert np.ptp(late) / 2 == pytest.approx(0.02, rel=0.05)
    t = np.arange(1, len(xs) + 1)[2000:] * DT
    assert np.max(np.abs(late - traj(t).x_m[:, 0])) < 0.2 * 0.02


def test_hand_force_is_the_impedance_law():
    intended = operator.Trajectory(np.array([0.1, 0.0]), np.array([0.2, 0.0]), np.array([1.0, -2.0]))
    f = operator.hand_force(HAND, intended, np.array([0.09, 0.01]), np.array([0.1, 0.3]))
    expected = 300.0 * np.array([0.01, -0.01]) + 5.0 * np.array([0.1, -0.3]) + 0.5 * np.array([1.0, -2.0])
    np.testing.assert_allclose(f, expected)


def test_pushing_into_a_wall_settles_at_the_series_spring_force():
    wall = tissue.TissueParams(stiffness_n_per_m=1e3)
    x_wall = 0.01

    def traj(t):
        return operator.hold(t, np.array([0.02]))  # intends to be 10 mm beyond the wall

    def external(state):
        return -tissue.wall_force_1dof(state.x_m, x_wall, wall)

    _xs, fs, state = _simulate(traj, 3.0, np.array([0.0]), external)
    k_h, k_w = HAND.stiffness_n_per_m, wall.stiffness_n_per_m
    assert fs[-1, 0] == pytest.approx(k_h * k_w / (k_h + k_w) * 0.01, rel=1e-3)
    assert state.x_m[0] == pytest.approx(x_wall + k_h / (k_h + k_w) * 0.01, rel=1e-3)


def test_batched_operator_equals_per_item():
    rng = np.random.default_rng(8)
    k = rng.uniform(100, 800, (5, 3))
    params = OperatorParams(stiffness_n_per_m=k)
    state = CoupledState(np.zeros((5, 3)), np.zeros((5, 3)))
    singles = [CoupledState(np.zeros(3), np.zeros(3)) for _ in range(5)]
    for step in range(100):
        intended = operator.sinusoid(np.full(5, step * DT), np.zeros(3), np.array([0.01, 0.02, 0.0]), 2.0)
        force = rng.normal(0, 0.1, (5, 3))
        state, _ = operator.coupled_step(
            params, state, CoupledInputs(intended, force, DEVICE_MASS, DEVICE_DAMPING), DT
        )
        for i in range(5):
            one = operator.Trajectory(intended.x_m[i], intended.v_m_per_s[i], intended.a_m_per_s2[i])
            singles[i], _ = operator.coupled_step(
                OperatorParams(stiffness_n_per_m=k[i]),
                singles[i],
                CoupledInputs(one, force[i], DEVICE_MASS, DEVICE_DAMPING),
                DT,
            )
            np.testing.assert_allclose(state.x_m[i], singles[i].x_m, rtol=0, atol=1e-15)
