"""The force-bounding law on multi-DOF arms (report section 6.3): the 2-DOF linear-joint example, (6.33),
and the unknown-normal case."""

from dataclasses import replace

import numpy as np
import pytest

from console.safety import (
    SafetyParams,
    SafetyState,
    available_joint_torque,
    filter_cartesian,
    normal_coordinates,
    normal_force_capability_n,
    normal_force_direction,
    normal_mass_kg,
    two_dof_cartesian_inertia,
    upper_speed_m_s,
)
from console.safety.contact_model import step_contact

M_JOINT = np.diag([3.0, 1.0])  # m1 + m2 = 3 kg on joint 1, m2 = 1 kg on joint 2 (eq. 6.24)
K_N_PER_M = 1e4


def _rot(theta):
    """Rows: the inward normal and the tangent, in base coordinates (T of eq. 6.25)."""
    return np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])


def _advance(q, v, f, n, m_cart, h, k):
    """Exact step of ``M q'' = f - k max(d, 0) n``, ``d = n.q``: the normal row is the 1-DOF plant (6.28),
    the rest moves with a constant acceleration ``a_perp`` (the contact force enters along ``M^-1 n``)."""
    m_inv = np.linalg.inv(m_cart)
    m_n = normal_mass_kg(m_cart, n)
    u = m_n[..., None] * np.einsum("ij,...j->...i", m_inv, n)
    a_free = np.einsum("ij,...j->...i", m_inv, f)
    a_perp = a_free - np.einsum("...i,...i->...", n, a_free)[..., None] * u
    d, dd = np.einsum("...i,...i->...", n, q), np.einsum("...i,...i->...", n, v)
    tau_n = m_n * np.einsum("...i,...i->...", n, a_free)
    d1, dd1, d_hi, d_lo = step_contact(d, dd, tau_n, h, m_n, k)
    q1 = q + v * h + 0.5 * a_perp * h * h + u * (d1 - d - dd * h)[..., None]
    v1 = v + a_perp * h + u * (dd1 - dd)[..., None]
    return q1, v1, k * np.maximum(d_hi, 0.0), k * np.maximum(d_lo, 0.0)


def test_normal_mass_of_the_2dof_arm():
    """Eqs. (6.25)-(6.28): 1/m = [1 0] M~^-1 [1 0]^T with M~ = T M T^-1; the same from the base frame."""
    theta = np.deg2rad(30.0)
    m_tilde = two_dof_cartesian_inertia(2.0, 1.0, _rot(theta))
    expected = 1.0 / (np.cos(theta) ** 2 / 3.0 + np.sin(theta) ** 2 / 1.0)
    assert normal_mass_kg(m_tilde, np.array([1.0, 0.0])) == pytest.approx(expected, rel=1e-12)
    assert normal_mass_kg(M_JOINT, _rot(theta)[0]) == pytest.approx(expected, rel=1e-12)


def test_exact_2dof_step_matches_a_fine_integration():
    """The decomposition used by the tests against plain velocity Verlet of (6.24) with the contact spring."""
    n = _rot(0.4)[0]
    q, v, f = -0.002 * n + np.array([0.01, 0.0]), 1.5 * n + np.array([0.3, -0.2]), np.array([20.0, -5.0])
    q1, v1, _, _ = _advance(q, v, f, n, M_JOINT, 2e-3, K_N_PER_M)
    qr, vr, h = q.copy(), v.copy(), 2e-3 / 20000
    m_inv = np.linalg.inv(M_JOINT)

    def acc(x):
        return m_inv @ (f - K_N_PER_M * max(n @ x, 0.0) * n)

    for _ in range(20000):
        a = acc(qr)
        qr = qr + vr * h + 0.5 * a * h * h
        vr = vr + 0.5 * (a + acc(qr)) * h
    np.testing.assert_allclose(q1, qr, atol=1e-9)
    np.testing.assert_allclose(v1, vr, atol=1e-6)


def test_the_layer_leaves_the_tangential_motion_as_commanded():
    """The correction is along M~ n / m_n: normal acceleration changed, tangential acceleration untouched."""
    rng = np.random.default_rng(0)
    n = _rot(0.5)[0]
    p = SafetyParams(k_max_n_per_m=K_N_PER_M, f_max_n=20.0)
    v = rng.uniform(-2, 2, (200, 2))
    f_env = -rng.uniform(0, 30, 200)[:, None] * n
    f_cmd = rng.uniform(-100, 100, (200, 2))
    f_out, _, hit = filter_cartesian(
        p, SafetyState.initial((200,), True), v, n, f_env, f_cmd, 5e-5, m_cart=M_JOINT
    )
    assert hit.any()
    t = _rot(0.5)[1]
    m_inv = np.linalg.inv(M_JOINT)
    np.testing.assert_allclose(f_out @ m_inv @ t, f_cmd @ m_inv @ t, atol=1e-9)
    delta, f_dir = f_out - f_cmd, normal_force_direction(M_JOINT, n)
    np.testing.assert_allclose(delta[:, 0] * f_dir[1] - delta[:, 1] * f_dir[0], 0.0, atol=1e-9)


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 70.0])
def test_2dof_arm_keeps_the_contact_force_in_the_band(theta_deg):
    """Eqs. (6.24)-(6.28): a PD pushing the tip 5 cm into an inclined surface while sliding along it."""
    rng = np.random.default_rng(int(theta_deg))
    rot = _rot(np.deg2rad(theta_deg))
    n, t = rot
    tau_max = np.array([300.0, 150.0])
    cap = float(normal_force_capability_n(tau_max, np.eye(2), M_JOINT, n))
    p = SafetyParams(tau_max_n=cap, k_max_n_per_m=K_N_PER_M, f_min_n=0.5, f_max_n=0.5 * cap)
    batch, h = 64, 5e-5
    # Start in the approach-phase safe set: inward speed below the normal row's approach speed (6.14).
    v_app = float(upper_speed_m_s(replace(p, m_kg=float(normal_mass_kg(M_JOINT, n))), 0.0))
    q = -rng.uniform(0.005, 0.02, batch)[:, None] * n + rng.uniform(-0.1, 0.1, batch)[:, None] * t
    v = rng.uniform(0.3, 1.0, batch)[:, None] * v_app * n + rng.uniform(-1.0, 1.0, batch)[:, None] * t
    target = 0.05 * n + rng.uniform(-0.2, 0.2, batch)[:, None] * t
    state = SafetyState.initial((batch,))
    peak, least = np.zeros(batch), np.full(batch, np.inf)
    for i in range(1200):
        f_env = -K_N_PER_M * np.maximum(q @ n, 0.0)[:, None] * n
        if i % 20 == 0:  # the high-level PD runs at 1 kHz
            f_cmd = 4000.0 * (target - q) - 60.0 * v
        was = state.in_contact | (-f_env @ n >= p.f_min_n)
        f_out, state, _ = filter_cartesian(p, state, v, n, f_env, f_cmd, h, m_cart=M_JOINT)
        q, v, f_hi, f_lo = _advance(q, v, f_out, n, M_JOINT, h, K_N_PER_M)
        peak = np.maximum(peak, f_hi)
        least = np.where(was, np.minimum(least, f_lo), least)
    assert state.in_contact.all()
    assert np.all(peak <= p.f_max_n * (1 + 1e-9))
    assert np.all(least >= p.f_min_n * (1 - 1e-9))


def test_available_torque_after_feedback_linearization():
    """Eq. (6.33): |v_i| <= tau_i,max - sigma_max(J^T) sup ||C~ x' + N~||."""
    jac = np.array([[2.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(available_joint_torque([10.0, 10.0], jac, 3.0), [4.0, 4.0])
    np.testing.assert_allclose(available_joint_torque([10.0, 1.0], jac, 3.0), [4.0, 0.0])


def test_normal_capability_saturates_exactly_one_joint():
    """Pure normal actuation at tau_m puts the most loaded joint exactly at its available torque."""
    jac = np.array([[1.0, 0.3], [-0.2, 0.8]])
    m_cart = np.array([[2.0, 0.4], [0.4, 1.5]])
    n = np.array([0.6, 0.8])
    avail = np.array([50.0, 30.0])
    cap = normal_force_capability_n(avail, jac, m_cart, n)
    torques = jac.T @ (cap * normal_force_direction(m_cart, n))
    assert np.max(np.abs(torques) / avail) == pytest.approx(1.0, rel=1e-12)


def test_unknown_normal_bounds_the_speed_then_the_contact_force():
    """Report 6.3: without a normal the speed magnitude is bounded, so every touch-down is safe whatever
    the surface's orientation; after touch-down the contact force gives the normal."""
    rng = np.random.default_rng(7)
    batch, h, m = 128, 2e-4, 1.0
    p = SafetyParams(k_max_n_per_m=K_N_PER_M)
    n = rng.normal(size=(batch, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # From 15 cm at up to 3 m/s: room to brake to the approach speed (5 cm at tau_m / m = 80 m/s^2).
    q = -0.15 * n + rng.normal(scale=0.02, size=(batch, 3))
    v = 2.0 * n + rng.normal(scale=0.5, size=(batch, 3))
    state = SafetyState.initial((batch,))
    peak, least = np.zeros(batch), np.full(batch, np.inf)
    m_cart = m * np.eye(3)
    for i in range(1000):
        if i % 5 == 0:  # a command pushing toward a point 2 cm inside, with random lateral force
            f_cmd = 2000.0 * (0.02 * n - q) - 40.0 * v + rng.normal(scale=20.0, size=(batch, 3))
        d = np.einsum("bi,bi->b", q, n)
        f_env = -K_N_PER_M * np.maximum(d, 0.0)[:, None] * n
        was = state.in_contact.copy()
        f_out, state, _ = filter_cartesian(p, state, v, None, f_env, f_cmd, h)
        q, v, f_hi, f_lo = _advance(q, v, f_out, n, m_cart, h, K_N_PER_M)
        peak = np.maximum(peak, f_hi)
        least = np.where(was, np.minimum(least, f_lo), least)
    assert state.in_contact.all()
    assert np.all(peak <= p.f_max_n * 1.01)
    assert np.all(least >= p.f_min_n * 0.99)


def test_normal_coordinates_for_the_state_point():
    c = normal_coordinates([0, 0, 0.01], [0, 0, 0.2], [0, 0, 1.0], [0, 0, 0.0], [0, 0, -5.0])
    assert c["distance_m"] == pytest.approx(-0.01)
    assert c["v_normal_m_s"] == pytest.approx(0.2) and c["f_normal_n"] == pytest.approx(5.0)


def test_bad_inputs_are_refused_or_neutralized():
    p = SafetyParams()
    with pytest.raises(ValueError):
        filter_cartesian(p, SafetyState.initial(), [0, 0], [0.0, 0.0], [0, 0], [1, 1], 5e-5, m_cart=M_JOINT)
    f, _, hit = filter_cartesian(p, SafetyState.initial(), [0.1, 0], [1.0, 0.0], [-1, 0], [np.nan, 1], 5e-5)
    assert np.all(np.isfinite(f)) and hit


@pytest.mark.parametrize("m_kg, dt_s", [(1.0, 5e-5), (0.5, 1e-3)])
def test_single_tip_float_path_equals_the_array_path(m_kg, dt_s):
    """One tip (3,) takes the float path; a batch of one the array path: both give the same."""
    p = SafetyParams(m_kg=m_kg, tau_max_n=20.0, k_min_n_per_m=100.0, f_max_n=10.0, substeps=1)
    rng = np.random.default_rng(17)
    for _ in range(2000):
        n = rng.normal(size=3) * rng.choice([1.0, 1e-3])
        v = rng.normal(0, 0.3, 3) * rng.choice([1.0, 0.0])
        f_env = -n / np.linalg.norm(n) * rng.uniform(-1.0, 15.0)
        f_cmd = rng.normal(0, 15, 3)
        if rng.random() < 0.05:
            f_cmd[rng.integers(3)] = rng.choice([np.nan, np.inf])
        if rng.random() < 0.03:
            v[rng.integers(3)] = np.nan
        contact, release = bool(rng.random() < 0.5), bool(rng.random() < 0.1)
        one = filter_cartesian(p, SafetyState(np.bool_(contact)), v, n, f_env, f_cmd, dt_s, release=release)
        ref = filter_cartesian(
            p, SafetyState(np.array([contact])), v[None], n[None], f_env[None], f_cmd[None], dt_s,
            release=np.array([release]),
        )  # fmt: skip
        assert one[0].shape == (3,)
        np.testing.assert_allclose(one[0], ref[0][0], rtol=0, atol=1e-12)
        assert one[1].in_contact == ref[1].in_contact[0] and one[2] == ref[2][0]
