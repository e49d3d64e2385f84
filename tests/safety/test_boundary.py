"""Golden values and checks of the safe set of the 1-DOF force-bounding game (report section 6.2)."""

import json

import numpy as np
import pytest

from console.safety import (
    SafetyParams,
    approach_speed_m_s,
    least_force_n,
    lower_margin_n,
    lower_speed_m_s,
    peak_force_n,
    safe_set_boundary,
    state_point,
    upper_margin_n,
    upper_speed_m_s,
)
from console.safety.contact_model import step_contact

REPORT = SafetyParams()  # m = 1 kg, tau_m = 80 N, k_max = 1e4 N/m, [0.5, 50] N (section 6.2.3)


def _hold(f0_n, v0_m_s, tau_n, k_n_per_m, t_s=0.05, n=50):
    """Extreme contact forces while holding ``tau_n`` from the state (exact plant, peaks inside steps too)."""
    x = np.asarray(f0_n, float) / k_n_per_m
    v = np.asarray(v0_m_s, float)
    hi, lo = x.copy(), x.copy()
    for _ in range(n):
        x, v, x_hi, x_lo = step_contact(x, v, tau_n, t_s / n, REPORT.m_kg, k_n_per_m)
        hi, lo = np.maximum(hi, x_hi), np.minimum(lo, x_lo)
    return k_n_per_m * hi, k_n_per_m * lo


def test_approach_speed_is_1_0247_m_s():
    """Eq. (6.14) with F(0) = 0: sqrt(((tau_m + F_max)^2 - tau_m^2) / (m k)) = 1.0247 m/s ("1.02 m/s")."""
    assert approach_speed_m_s(REPORT) == pytest.approx(np.sqrt((130.0**2 - 80.0**2) / 1e4), rel=1e-12)
    assert approach_speed_m_s(REPORT) == pytest.approx(1.0247, abs=5e-5)


def test_free_band_at_20_n():
    """Eq. (6.23) with F0 = 20 N: -0.522 < x' < 0.831 m/s."""
    assert upper_speed_m_s(REPORT, 20.0) == pytest.approx(0.831, abs=5e-4)
    assert lower_speed_m_s(REPORT, 20.0) == pytest.approx(-0.522, abs=5e-4)


def test_braking_from_the_upper_boundary_peaks_at_exactly_f_max():
    """Eqs. (6.11)-(6.14): -tau_m from the boundary speed, k = k_max, peaks at F_max (touch-down and 20 N)."""
    f0 = np.array([0.0, 20.0, 45.0])
    peak, _ = _hold(f0, upper_speed_m_s(REPORT, f0), -REPORT.tau_max_n, REPORT.k_max_n_per_m)
    np.testing.assert_allclose(peak, REPORT.f_max_n, rtol=1e-9)


def test_touch_down_at_the_approach_speed_peaks_at_f_max():
    """The approach case from just off the wall: free flight, contact at 1.0247 m/s, braking at -tau_m."""
    x, v = np.array(-1e-3), np.sqrt(approach_speed_m_s(REPORT) ** 2 + 2 * REPORT.tau_max_n * 1e-3)
    hi = x
    for _ in range(40):
        x, v, x_hi, _ = step_contact(x, v, -REPORT.tau_max_n, 1e-3, 1.0, REPORT.k_max_n_per_m)
        hi = max(hi, x_hi)
    assert REPORT.k_max_n_per_m * hi == pytest.approx(REPORT.f_max_n, rel=1e-9)


def test_pushing_from_the_lower_boundary_bottoms_out_at_exactly_f_min():
    """Eqs. (6.19)-(6.22): +tau_m from the lower boundary, k = k_max, bottoms out at F_min."""
    f0 = np.array([0.5, 20.0, 50.0])
    _, least = _hold(f0, lower_speed_m_s(REPORT, f0), REPORT.tau_max_n, REPORT.k_max_n_per_m)
    np.testing.assert_allclose(least, REPORT.f_min_n, rtol=1e-9, atol=1e-9)


def test_extreme_forces_match_eqs_6_10_and_6_18():
    """F_peak = tau + sqrt(k m v^2 + (tau - F)^2) and F_least = tau - sqrt(...) against simulation."""
    rng = np.random.default_rng(3)
    f0 = rng.uniform(10.0, 40.0, 50)
    v0 = rng.uniform(-0.3, 0.3, 50)
    tau = rng.uniform(-5.0, 60.0, 50)
    k = rng.uniform(5e3, 1e4, 50)
    peak, least = _hold(f0, v0, tau, k, t_s=0.1, n=100)
    # Only runs that stay in contact follow the ellipse all the way round.
    keep = least_force_n(f0, v0, tau, k, 1.0) > 0.0
    np.testing.assert_allclose(peak[keep], peak_force_n(f0, v0, tau, k, 1.0)[keep], rtol=1e-9)
    np.testing.assert_allclose(least[keep], least_force_n(f0, v0, tau, k, 1.0)[keep], rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("k", [1e3, 3e3, 1e4])
def test_saddle_play_keeps_the_set_invariant_for_every_stiffness(k):
    """Along -tau_m, d/dt [k_max m v^2 + (tau_m + F)^2] = 2 v (tau_m + F)(k - k_max) <= 0: it stays in S."""
    f, v = 10.0, float(upper_speed_m_s(REPORT, 10.0))
    x = f / k
    for _ in range(300):
        x, v, _, _ = step_contact(x, v, -REPORT.tau_max_n, 1e-4, 1.0, k)
        if v <= 0:
            break
        assert upper_margin_n(REPORT, k * max(x, 0), v) <= 1e-9


def test_boundary_does_not_depend_on_k_min():
    """The opponent's best play is k_max on both sides, eqs. (6.11) and (6.19)."""
    soft = SafetyParams(k_min_n_per_m=10.0)
    f = np.linspace(0.5, 50.0, 7)
    np.testing.assert_array_equal(upper_speed_m_s(soft, f), upper_speed_m_s(REPORT, f))
    np.testing.assert_array_equal(lower_speed_m_s(soft, f), lower_speed_m_s(REPORT, f))


def test_margins_agree_with_the_speed_curves():
    """Inside (6.23) exactly when upper margin <= 0 and lower margin >= 0."""
    rng = np.random.default_rng(0)
    f = rng.uniform(0.5, 50.0, 1000)
    v = rng.uniform(-1.2, 1.2, 1000)
    inside = (v <= upper_speed_m_s(REPORT, f)) & (v >= lower_speed_m_s(REPORT, f))
    by_margin = (upper_margin_n(REPORT, f, v) <= 0) & (lower_margin_n(REPORT, f, v) >= 0)
    np.testing.assert_array_equal(inside, by_margin)


def test_boundary_curves_are_continuous_through_the_force_bounds():
    """The signed continuation: zero speed at F_max (upper) and F_min (lower), sign change across."""
    assert upper_speed_m_s(REPORT, 50.0) == 0.0
    assert upper_speed_m_s(REPORT, 50.1) < 0.0 < upper_speed_m_s(REPORT, 49.9)
    assert lower_speed_m_s(REPORT, 0.5) == 0.0
    assert lower_speed_m_s(REPORT, 0.4) > 0.0 > lower_speed_m_s(REPORT, 0.6)


def test_safe_set_boundary_is_json_ready_and_closed():
    b = safe_set_boundary(REPORT, n=51)
    json.dumps(b)
    assert len(b["contact_force_n"]) == len(b["contact_upper_m_s"]) == len(b["contact_lower_m_s"]) == 51
    assert b["outline_force_n"][0] == b["outline_force_n"][-1]
    assert b["outline_velocity_m_s"][0] == b["outline_velocity_m_s"][-1]
    assert b["approach_upper_m_s"][0] == pytest.approx(1.0247, abs=5e-5)
    with pytest.raises(ValueError):
        safe_set_boundary(REPORT, n=1)


def test_state_point_reports_side_and_distance():
    inside = state_point(REPORT, 20.0, 0.1, True)
    assert inside["inside"] and inside["to_upper_m_s"] == pytest.approx(0.831 - 0.1, abs=5e-4)
    assert not state_point(REPORT, 20.0, 0.9, True)["inside"]
    approach = state_point(REPORT, 0.0, -3.0, False)
    assert approach["inside"] and approach["to_lower_m_s"] is None
    json.dumps(approach)
