"""Properties of the sampled force-bounding law over many random plants, states and commands (report 6.2).

Each hypothesis example draws the layer's parameters and a sample period, then simulates a whole batch of
cases at once along the batch axis (stiffness, initial state and command policy per case) on the exact
contact plant, so thousands of cases run in a few seconds.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from console.safety import SafetyParams, SafetyState, lower_speed_m_s, step, upper_speed_m_s
from console.safety.boundary import lower_margin_n
from console.safety.contact_model import step_contact

BATCH = 256
#: The brief's tolerance on the bounds; the law is exact, so the tests also hold it to rounding.
TOL = 0.01

params_st = st.builds(
    lambda m, tm, fmax_frac, fmin_frac, kmax, kratio: SafetyParams(
        m_kg=m,
        tau_max_n=tm,
        f_max_n=fmax_frac * tm,
        f_min_n=fmin_frac * fmax_frac * tm,
        k_max_n_per_m=kmax,
        k_min_n_per_m=kmax * kratio,
    ),
    m=st.floats(0.2, 5.0),
    tm=st.floats(10.0, 200.0),
    fmax_frac=st.floats(0.2, 1.0),
    fmin_frac=st.floats(0.005, 0.3),
    kmax=st.floats(1e3, 3e4),
    kratio=st.floats(0.05, 1.0),
)


def _commands(rng, policy, p, f, v, n):
    """Command policies: random, push, pull, toward the nearer bound, along the motion, square wave."""
    tm = p.tau_max_n
    mid = 0.5 * (p.f_min_n + p.f_max_n)
    options = np.stack(
        [
            rng.uniform(-1.5 * tm, 1.5 * tm, f.shape),
            np.full(f.shape, tm),
            np.full(f.shape, -tm),
            np.where(f > mid, tm, -tm),
            np.where(v >= 0.0, tm, -tm),
            np.where((n // 7) % 2 == 0, tm, -tm) * np.ones(f.shape),
        ]
    )
    return np.take_along_axis(options, policy[None], axis=0)[0]


def _run(p, h, k, x, v, contact, policy, rng, n_steps, from_inside=False):
    """Simulate; return the largest force, and the least force after the layer's contact phase began (with
    ``from_inside``: after it was first in contact inside the lower safe set (6.21), where the guarantee
    starts; a contact first seen outside it, the tool already pulling away faster than ``+tau_m`` can stop,
    is fought with the saddle control but may dip below ``F_min`` for a sample)."""
    state = SafetyState(contact.copy())
    f_peak = k * np.maximum(x, 0.0)
    f_least = np.where(contact, k * np.maximum(x, 0.0), np.inf)
    inside = contact.copy()
    for n in range(n_steps):
        f = k * np.maximum(x, 0.0)
        cmd = _commands(rng, policy, p, f, v, n)
        latched = state.in_contact | ((f >= p.f_min_n) & (f > 0.0))
        inside = inside | (latched & (lower_margin_n(p, f, v) >= 0.0))
        was_contact = inside if from_inside else latched
        tau, state, _ = step(p, state, v, f, cmd, h)
        x, v, x_hi, x_lo = step_contact(x, v, tau, h, p.m_kg, k)
        f_peak = np.maximum(f_peak, k * np.maximum(x_hi, 0.0))
        f_least = np.where(was_contact, np.minimum(f_least, k * np.maximum(x_lo, 0.0)), f_least)
    return f_peak, f_least


def _sample_period(p, h_s):
    # Keep k_max h^2 / m well inside the box bound's validity (the layer refuses longer samples).
    return min(h_s, 0.3 * np.sqrt(p.m_kg / p.k_max_n_per_m))


@settings(max_examples=20, deadline=None)
@given(p=params_st, h_s=st.sampled_from([2e-5, 5e-5, 2e-4, 1e-3]), seed=st.integers(0, 2**32 - 1))
def test_force_never_leaves_the_band_from_any_safe_contact_state(p, h_s, seed):
    """Eq. (6.23) sampled: any k in [k_min, k_max], any state in S, any command: F stays in [F_min, F_max]."""
    rng = np.random.default_rng(seed)
    h = _sample_period(p, h_s)
    k = rng.uniform(p.k_min_n_per_m, p.k_max_n_per_m, BATCH)
    f0 = rng.uniform(p.f_min_n, p.f_max_n, BATCH)
    lo, up = lower_speed_m_s(p, f0), upper_speed_m_s(p, f0)
    v0 = lo + (up - lo) * rng.beta(0.3, 0.3, BATCH)  # crowd the boundaries: that is where it matters
    policy = rng.integers(0, 6, BATCH)
    f_peak, f_least = _run(p, h, k, f0 / k, v0, np.ones(BATCH, bool), policy, rng, 120)
    assert np.all(f_peak <= p.f_max_n * (1.0 + 1e-9) + 1e-9), f_peak.max()
    assert np.all(f_least >= p.f_min_n * (1.0 - 1e-9) - 1e-9), f_least.min()
    assert np.all(f_peak <= p.f_max_n * (1.0 + TOL)) and np.all(f_least >= p.f_min_n * (1.0 - TOL))


@settings(max_examples=20, deadline=None)
@given(p=params_st, h_s=st.sampled_from([5e-5, 2e-4, 1e-3]), seed=st.integers(0, 2**32 - 1))
def test_approach_never_exceeds_f_max_and_keeps_contact_once_made(p, h_s, seed):
    """Approach (6.14) at F = 0: any safe speed, any command: touch-down peaks <= F_max, no loss after."""
    rng = np.random.default_rng(seed)
    h = _sample_period(p, h_s)
    k = rng.uniform(p.k_min_n_per_m, p.k_max_n_per_m, BATCH)
    v_app = float(upper_speed_m_s(p, 0.0))
    v0 = rng.uniform(-0.5 * v_app, v_app, BATCH)
    n_steps = 150
    x0 = -rng.uniform(0.0, 0.5 * v_app * n_steps * h, BATCH)  # close enough to touch within the run
    policy = rng.integers(0, 6, BATCH)
    f_peak, f_least = _run(p, h, k, x0, v0, np.zeros(BATCH, bool), policy, rng, n_steps, from_inside=True)
    assert np.all(f_peak <= p.f_max_n * (1.0 + 1e-9) + 1e-9), f_peak.max()
    assert np.all(f_least >= p.f_min_n * (1.0 - 1e-9) - 1e-9), f_least.min()
    assert np.all(f_peak <= p.f_max_n * (1.0 + TOL))


def test_a_contact_first_seen_outside_the_lower_set_is_fought_not_guaranteed():
    """The case hypothesis found (seed 38): the force crosses F_min within a sample while the command pulls
    away, so the layer first sees contact with the tool already leaving faster than +tau_m can stop it. It
    plays the saddle control at once, the force dips below F_min for that sample only, and from the next
    state inside the set the bound holds."""
    p = SafetyParams(m_kg=0.203125, tau_max_n=10.0, k_min_n_per_m=4498.5, k_max_n_per_m=17994.0, f_min_n=1.25,
                     f_max_n=10.0)  # fmt: skip
    k, f0, v0 = 6055.577222562031, 1.2745, -0.0236  # as the layer first saw it: F >= F_min, leaving
    assert lower_margin_n(p, f0, v0) < 0.0  # outside the lower safe set
    state = SafetyState(np.zeros((), bool))
    tau, state, _ = step(p, state, v0, f0, -10.0, 1e-3)
    assert float(tau) == p.tau_max_n and bool(state.in_contact)  # the saddle control, contact latched
    x, v, _, x_lo = step_contact(np.array(f0 / k), np.array(v0), tau, 1e-3, p.m_kg, k)
    assert p.f_min_n * 0.98 < k * float(x_lo) < p.f_min_n  # a dip (1.2 %) for one sample
    f_least = np.inf
    for _ in range(200):  # pulling away all the while
        f = k * max(float(x), 0.0)
        tau, state, _ = step(p, state, v, f, -10.0, 1e-3)
        x, v, _, x_lo = step_contact(x, v, tau, 1e-3, p.m_kg, k)
        f_least = min(f_least, k * float(x_lo))
    assert f_least >= p.f_min_n * (1.0 - 1e-9)


@settings(max_examples=50, deadline=None)
@given(p=params_st, h_s=st.sampled_from([5e-5, 1e-3]), seed=st.integers(0, 2**32 - 1))
def test_outside_the_safe_set_the_law_plays_the_saddle_control(p, h_s, seed):
    """Above (6.14): -tau_m whatever the command; below (6.22) in contact: +tau_m (report 6.2.2)."""
    rng = np.random.default_rng(seed)
    h = _sample_period(p, h_s)
    f = rng.uniform(p.f_min_n, p.f_max_n, BATCH)
    cmd = rng.uniform(-2.0 * p.tau_max_n, 2.0 * p.tau_max_n, BATCH)
    contact = SafetyState(np.ones(BATCH, bool))
    above = upper_speed_m_s(p, f) + rng.exponential(0.1, BATCH) + 1e-9
    tau, _, hit = step(p, contact, above, f, cmd, h)
    assert np.all(tau == -p.tau_max_n)
    assert np.all(hit == (cmd > -p.tau_max_n))  # a command already at -tau_m is not overridden
    below = lower_speed_m_s(p, f) - rng.exponential(0.1, BATCH) - 1e-9
    tau, _, _ = step(p, contact, below, f, cmd, h)
    assert np.all(tau == p.tau_max_n)
    # Without contact the lower part is off: outward motion is left to the command.
    tau, _, _ = step(p, SafetyState(np.zeros(BATCH, bool)), below, np.zeros(BATCH), cmd, h)
    assert np.all(tau == np.clip(cmd, -p.tau_max_n, p.tau_max_n))


@settings(max_examples=50, deadline=None)
@given(p=params_st, seed=st.integers(0, 2**32 - 1))
def test_inside_the_safe_set_the_law_restricts_only_near_the_boundary(p, seed):
    """Least restrictive: the command passes wherever one sample of it cannot reach a boundary."""
    rng = np.random.default_rng(seed)
    h = 1e-6 * np.sqrt(p.m_kg / p.k_max_n_per_m)
    f = rng.uniform(p.f_min_n, p.f_max_n, BATCH)
    lo, up = lower_speed_m_s(p, f), upper_speed_m_s(p, f)
    v = lo + (up - lo) * rng.uniform(0.05, 0.95, BATCH)
    keep = (f > p.f_min_n + 0.05 * (p.f_max_n - p.f_min_n)) & (f < p.f_max_n - 0.05 * (p.f_max_n - p.f_min_n))
    cmd = rng.uniform(-p.tau_max_n, p.tau_max_n, BATCH)
    tau, _, hit = step(p, SafetyState(np.ones(keep.sum(), bool)), v[keep], f[keep], cmd[keep], h)
    np.testing.assert_array_equal(tau, cmd[keep])
    assert not hit.any()
