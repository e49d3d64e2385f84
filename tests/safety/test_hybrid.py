"""The switching law (6.23), its sampled implementation, and the report's two simulations (section 6.2.3)."""

import json

import numpy as np
import pytest

from console.safety import (
    SafetyParams,
    SafetyState,
    admissible_force_range,
    hybrid,
    lower_speed_m_s,
    make_onedof_filter,
    step,
    switching_law,
    upper_speed_m_s,
)
from console.safety.scenarios import run_approach, run_contact_sine

NAIVE = SafetyParams(sampled=False, substeps=1)
H_S = 5e-5  # the layer's default local sample (20 kHz)


@pytest.fixture(scope="module")
def approach():
    return run_approach(duration_s=0.45)


def test_naive_zero_order_hold_overshoots_to_53_8_n():
    """Eq. (6.23) sampled at 1 kHz and held: braking starts a sample late. The touch-down peaks at 52.0 N and
    the chattering against F_max that follows (the command keeps pushing) reaches 53.8 N within 0.6 s."""
    first = run_approach(NAIVE, duration_s=0.402)
    assert first["peak_force_n"] == pytest.approx(52.04, abs=0.01)
    out = run_approach(NAIVE, duration_s=0.6)
    assert out["peak_force_n"] == pytest.approx(53.8, abs=0.05)


def test_naive_zero_order_hold_loses_contact_on_the_rebound():
    """With the command dropped at contact, the late +tau_m of the lower boundary cannot stop the rebound."""
    out = run_approach(NAIVE, command="zero", duration_s=0.45)
    assert out["contact_lost"]
    assert out["peak_force_n"] > 1.01 * 50.0


def test_sampled_law_keeps_the_approach_below_f_max(approach):
    """Fig. 6.2 with the tightened law at 20 kHz: touch-down ~1.02 m/s, peak <= F_max, no bounce."""
    assert approach["contact_speed_m_s"] == pytest.approx(1.02, abs=0.005)
    assert approach["peak_force_n"] <= 50.0 + 1e-6
    assert approach["peak_force_n"] >= 49.9  # the law lets the force use the whole band
    assert not approach["contact_lost"]
    assert approach["min_force_after_contact_n"] >= 0.5
    assert approach["safety_interventions"] >= 2  # braking to the approach speed, then at contact
    json.dumps(approach)


def test_sampled_law_holds_contact_on_the_rebound():
    """Command dropped at contact: the F_min part catches the rebound at F_min (eq. 6.22), no loss."""
    out = run_approach(command="zero", duration_s=0.45)
    assert not out["contact_lost"]
    assert out["min_force_after_contact_n"] == pytest.approx(0.5, abs=0.005)
    assert out["peak_force_n"] <= 50.0 + 1e-6


def test_sampled_law_at_1_khz_alone_is_exact_but_approaches_slower():
    """Tightening by the worst case over 1 ms only: bounds exact, admissible touch-down 0.948 m/s."""
    out = run_approach(SafetyParams(substeps=1), duration_s=0.45)
    assert out["peak_force_n"] <= 50.0 + 1e-6
    assert out["contact_speed_m_s"] == pytest.approx(0.948, abs=0.002)
    assert not out["contact_lost"]


def test_without_the_layer_the_approach_exceeds_f_max():
    assert run_approach(layer=False, duration_s=0.45)["peak_force_n"] > 100.0


def test_contact_sine_force_stays_within_bounds():
    """Fig. 6.3: a PD tracking a sinusoid that asks for -15..65 N; the force stays in [F_min, F_max]."""
    out = run_contact_sine(duration_s=1.0)
    assert out["peak_force_n"] <= 50.0 * 1.01
    assert out["min_force_after_contact_n"] >= 0.5 * 0.99
    assert out["force_within_bounds"] and not out["contact_lost"]
    assert out["switches_per_s"] > 10.0
    bare = run_contact_sine(duration_s=1.0, layer=False)
    assert bare["contact_lost"] and not bare["force_within_bounds"]


def test_series_only_on_request():
    small = run_approach(duration_s=0.02)
    assert "series" not in small
    full = run_approach(duration_s=0.02, series=True)
    assert len(full["series"]["t_s"]) == 20 and len(full["series"]["tau_applied_n"]) == 20
    json.dumps(full)


def _grid(n=40):
    """States over the contact band, off the corners where a boundary meets F_min or F_max exactly."""
    f, v = np.meshgrid(np.linspace(0.6, 49.9, n), np.linspace(-1.2, 1.2, n))
    return f.ravel(), v.ravel()


def test_outside_the_upper_boundary_the_law_brakes_at_minus_tau_m():
    """Beyond (6.14) the saddle control -tau_m, whatever the command (continuous and sampled law)."""
    f, v = _grid()
    out = v > upper_speed_m_s(SafetyParams(), f)
    cmd = np.random.default_rng(0).uniform(-80.0, 80.0, f.shape)
    for p in (SafetyParams(), NAIVE):
        tau, _, hit = step(p, SafetyState.initial((out.sum(),), True), v[out], f[out], cmd[out], H_S)
        np.testing.assert_array_equal(tau, -80.0)
        assert hit.all()


def test_below_the_lower_boundary_the_law_pushes_at_plus_tau_m():
    """Below (6.22), in contact, the saddle control +tau_m, whatever the command."""
    f, v = _grid()
    out = v < lower_speed_m_s(SafetyParams(), f)
    cmd = np.random.default_rng(1).uniform(-80.0, 80.0, f.shape)
    for p in (SafetyParams(), NAIVE):
        tau, _, _ = step(p, SafetyState.initial((out.sum(),), True), v[out], f[out], cmd[out], H_S)
        np.testing.assert_array_equal(tau, 80.0)


def test_deep_inside_the_safe_set_every_command_passes():
    """Least restrictive: away from the boundary by more than one sample's reach, the command is untouched."""
    rng = np.random.default_rng(2)
    f = rng.uniform(5.0, 45.0, 5000)
    v = rng.uniform(-0.3, 0.3, 5000) * np.sqrt((50.0 - f) * (f - 0.5)) / 24.0
    cmd = rng.uniform(-80.0, 80.0, 5000)
    tau, _, hit = step(SafetyParams(), SafetyState.initial(f.shape, True), v, f, cmd, H_S)
    np.testing.assert_array_equal(tau, cmd)
    assert not hit.any()


def test_admissible_range_shrinks_to_the_saddle_control_at_the_boundary():
    """At the boundary nothing but the saddle control is admissible; just inside, a continuous range opens."""
    p = SafetyParams()
    f = np.array([0.0, 20.0, 49.0])
    _, hi = admissible_force_range(p, f, upper_speed_m_s(p, f), H_S)
    np.testing.assert_array_equal(hi, -80.0)
    _, hi_in = admissible_force_range(p, f, upper_speed_m_s(p, f) - 0.02, H_S)
    assert np.all(hi_in > -80.0)
    v = np.linspace(0.9, 1.03, 200)
    _, hi_v = admissible_force_range(p, np.zeros_like(v), v, H_S)
    assert np.all(np.diff(hi_v) <= 0.0)  # more speed, less admissible push
    # No jump: with a grid step dv the clip moves by about (m / h) dv at most.
    assert np.max(np.abs(np.diff(hi_v))) < 1.5 * np.diff(v)[0] / H_S


def test_approach_phase_enforces_only_the_upper_bound():
    """Before contact (F < F_min) the lower part of (6.23) is off; it latches on at F >= F_min (6.2.2)."""
    p = SafetyParams()
    s = SafetyState.initial()
    tau, s, _ = step(p, s, -3.0, 0.0, -80.0, H_S)
    assert tau == -80.0 and not s.in_contact
    tau, s, _ = step(p, s, 0.1, 0.6, 0.0, H_S)
    assert s.in_contact
    tau, s, _ = step(p, s, -0.1, 0.4, -80.0, H_S)
    assert tau == 80.0 and s.in_contact  # below F_min in contact: push back
    tau, s, _ = step(p, s, -0.1, 0.4, -80.0, H_S, release=True)
    assert tau == -80.0 and not s.in_contact


def test_switching_law_matches_the_sampled_law_far_from_the_boundary():
    """Differential: inside the set both implementations pass the command; outside both play the saddle."""
    f, v = _grid(30)
    cmd = np.full(f.shape, 12.0)
    contact = np.ones(f.shape, bool)
    naive = switching_law(SafetyParams(), contact, f, v, cmd)
    sampled, _, _ = step(SafetyParams(), SafetyState(contact), v, f, cmd, 1e-7)
    np.testing.assert_allclose(sampled, naive, atol=1e-3)


def test_batched_step_matches_per_item():
    rng = np.random.default_rng(4)
    f, v, cmd = rng.uniform(0, 55, 64), rng.uniform(-1.2, 1.2, 64), rng.uniform(-90, 90, 64)
    contact = rng.random(64) < 0.5
    p = SafetyParams(smoothing_m_s=0.05)
    batched, s_b, hit_b = step(p, SafetyState(contact), v, f, cmd, H_S)
    for i in range(64):
        one, s_1, hit_1 = step(p, SafetyState(np.array(contact[i])), v[i], f[i], cmd[i], H_S)
        assert one == batched[i] and s_1.in_contact == s_b.in_contact[i] and hit_1 == hit_b[i]


def test_smoothing_tends_continuously_to_minus_tau_m():
    """Report 6.2.3: as the velocity nears the upper boundary the force goes smoothly to -tau_m."""
    p = SafetyParams(smoothing_m_s=0.1)
    v = np.linspace(0.5, 1.0247, 400)
    tau, _, _ = step(p, SafetyState.initial(v.shape), v, np.zeros_like(v), np.full(v.shape, 40.0), H_S)
    assert tau[0] == 40.0 and tau[-1] == -80.0
    assert np.all(np.diff(tau) <= 1e-9)
    # The blend moves by (120 N / band) dv per grid step; the clip at the end by about (m / h) dv.
    assert np.max(np.abs(np.diff(tau))) < 1.5 * np.diff(v)[0] / H_S
    out = run_approach(p, command="zero", duration_s=0.45)
    assert out["peak_force_n"] <= 50.0 + 1e-6 and not out["contact_lost"]


def test_non_finite_inputs_never_pass():
    p = SafetyParams()
    v, f, cmd = [0.1, np.nan, 0.1], [1.0, 1.0, np.inf], [np.nan, 5.0, 5.0]
    tau, _, hit = step(p, SafetyState.initial((3,)), v, f, cmd, H_S)
    assert np.all(np.isfinite(tau)) and hit.all()
    assert tau[1] == 0.0 and tau[2] == 0.0


def test_disabled_layer_passes_commands_through():
    p = SafetyParams(enabled=False)
    tau, _, hit = step(p, SafetyState.initial((2,)), [5.0, 5.0], [60.0, 60.0], [200.0, -3.0], H_S)
    np.testing.assert_array_equal(tau, [200.0, -3.0])
    assert not hit.any()


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(m_kg=0.0),
        dict(k_min_n_per_m=2e4),
        dict(f_min_n=60.0),
        dict(f_max_n=90.0),
        dict(smoothing_m_s=-1.0),
        dict(substeps=0),
    ],
)
def test_params_are_checked(kwargs):
    with pytest.raises(ValueError):
        SafetyParams(**kwargs)


def test_a_sample_too_long_for_the_stiffness_is_refused():
    with pytest.raises(ValueError, match="too long"):
        step(SafetyParams(), SafetyState.initial(), 0.0, 0.0, 0.0, 0.01)


def test_onedof_hook_carries_the_phase_between_calls():
    """The simulator's hook ``safety(x_s, v_s, F_e, F_cmd, dt)`` keeps the contact phase per batch element."""
    hook = make_onedof_filter(SafetyParams())
    z = np.zeros(2)
    hook(z, np.array([0.1, 0.1]), np.array([0.0, 1.0]), np.array([1.0, 1.0]), 1e-3)
    np.testing.assert_array_equal(hook.in_contact, [False, True])
    out = hook(z, np.array([-0.1, -0.1]), np.array([0.3, 0.3]), np.array([-80.0, -80.0]), 1e-3)
    np.testing.assert_array_equal(out, [-80.0, 80.0])
    np.testing.assert_array_equal(hook.intervention_samples, [0, 1])


def _states(rng, n):
    """Random states and commands over and beyond the safe set, some non-finite."""
    f = rng.uniform(-5.0, 70.0, n)
    v = rng.uniform(-1.5, 1.5, n) * rng.choice([1.0, 1e-3, 0.0], n)
    cmd = rng.uniform(-120.0, 120.0, n)
    for a in (f, v, cmd):
        a[rng.random(n) < 0.03] = rng.choice([np.nan, np.inf, -np.inf])
    return f, v, cmd


@pytest.mark.parametrize(
    "p, h_s",
    [
        (SafetyParams(), H_S),
        (SafetyParams(m_kg=0.5, tau_max_n=20.0, k_min_n_per_m=100.0, f_max_n=10.0, substeps=1), 1e-3),
        (SafetyParams(maintain_contact=False, f_min_n=0.0), 1e-4),
    ],
    ids=["report", "loop", "no-contact-phase"],
)
def test_scalar_float_path_equals_the_array_path(p, h_s):
    """A 0-d call takes the float path; a batch of one element the array path: both give the same."""
    rng = np.random.default_rng(16)
    f, v, cmd = _states(rng, 3000)
    contact = rng.random(3000) < 0.5
    release = rng.random(3000) < 0.1
    for i in range(len(f)):
        one, s_1, hit_1 = step(
            p, SafetyState(np.bool_(contact[i])), v[i], f[i], cmd[i], h_s, release=release[i]
        )
        ref, s_r, hit_r = step(p, SafetyState(contact[i : i + 1]), v[i : i + 1], f[i : i + 1], cmd[i : i + 1],
                               h_s, release=release[i : i + 1])  # fmt: skip
        assert one.shape == () and one.dtype == float
        np.testing.assert_allclose(one, ref[0], rtol=0, atol=1e-12)
        assert s_1.in_contact == s_r.in_contact[0] and hit_1 == hit_r[0]
    ok = np.isfinite(f) & np.isfinite(v)
    lo, hi = admissible_force_range(p, f[ok], v[ok], h_s)
    for i, (f_i, v_i) in enumerate(zip(f[ok], v[ok], strict=True)):
        lo_1, hi_1 = hybrid.admissible_force_range_floats(p, float(f_i), float(v_i), h_s)
        assert lo_1 == pytest.approx(lo[i], abs=1e-12) and hi_1 == pytest.approx(hi[i], abs=1e-12)
