"""The exact sampled contact plant of eqs. (6.4)-(6.5) that the safety tests trust."""

import numpy as np

from console.safety.contact_model import step_contact, step_contact_scalar


def _verlet(x, v, tau, k, dt, n):
    """Fine velocity-Verlet reference, with the extremes it passes through."""
    h = dt / n
    hi, lo = x.copy(), x.copy()
    for _ in range(n):
        a = tau - k * np.maximum(x, 0.0)
        x = x + v * h + 0.5 * a * h * h
        v = v + 0.5 * (a + tau - k * np.maximum(x, 0.0)) * h
        hi, lo = np.maximum(hi, x), np.minimum(lo, x)
    return x, v, hi, lo


def test_step_matches_a_fine_reference_across_wall_crossings():
    """Eq. (6.5) with the piecewise spring (6.4): landings and lift-offs inside the step are exact."""
    rng = np.random.default_rng(0)
    n = 400
    x = rng.uniform(-2e-3, 2e-3, n)
    v = rng.uniform(-2.0, 2.0, n)
    tau = rng.uniform(-80.0, 80.0, n)
    k = rng.uniform(1e3, 1e4, n)
    got = step_contact(x, v, tau, 1e-3, 1.0, k)
    ref = _verlet(x, v, tau, k, 1e-3, 4000)
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, atol=1e-8)


def test_scalar_and_batched_steps_agree():
    """Differential: the per-item float version against the batched one, edge states included."""
    rng = np.random.default_rng(1)
    n = 300
    x = rng.uniform(-1e-2, 1e-2, n)
    v = rng.uniform(-2.0, 2.0, n)
    tau = rng.uniform(-80.0, 80.0, n)
    x[:40], v[20:60], tau[50:70] = 0.0, 0.0, 0.0
    k = rng.uniform(1e3, 1e4, n)
    for dt in (5e-5, 1e-3, 2e-2):
        batched = np.array(step_contact(x, v, tau, dt, 1.0, k))
        rows = zip(x, v, tau, k, strict=True)
        single = np.array([step_contact_scalar(xi, vi, ti, dt, 1.0, ki) for xi, vi, ti, ki in rows]).T
        np.testing.assert_allclose(batched, single, rtol=1e-12, atol=1e-15)


def test_energy_is_conserved_over_many_bounces():
    """Constant push onto the wall: 1/2 m v^2 + 1/2 k max(x, 0)^2 - tau x is invariant across crossings."""
    x, v, tau, k = np.array([-0.01]), np.array([0.0]), 5.0, 1e4

    def energy(x, v):
        return 0.5 * v * v + 0.5 * k * np.maximum(x, 0.0) ** 2 - tau * x

    e0 = energy(x, v)
    lifts = 0
    for _ in range(500):
        x1, v1, _, _ = step_contact(x, v, tau, 4e-3, 1.0, k)
        lifts += int(x[0] >= 0.0 > x1[0])
        x, v = x1, v1
    assert lifts > 10
    np.testing.assert_allclose(energy(x, v), e0, rtol=1e-9)
