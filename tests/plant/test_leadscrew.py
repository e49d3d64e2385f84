"""Gross-stage axes: backlash lost motion, gap bounds, saturation, stroke limits, batching."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from console.plant import leadscrew
from console.plant.leadscrew import LeadScrewInputs, LeadScrewParams

DT = 1e-3
P = LeadScrewParams()
W = np.array(P.backlash_si)
Z4 = np.zeros(4)


def _cycle(params, torque, n_push, n_pull=None):
    """+torque for n_push samples, then -torque for n_pull; returns the history of (state, output)."""
    state = leadscrew.init(params)
    hist = []
    for k in range(n_push + (n_push if n_pull is None else n_pull)):
        tau = torque if k < n_push else -torque
        state, out = leadscrew.step(params, state, LeadScrewInputs(tau, Z4), DT)
        hist.append((state, out))
    return hist


def test_backlash_reversal_costs_exactly_the_dead_zone_width_of_motor_travel():
    torque = np.array([0.01, 0.01, 0.01, 1e-3])
    hist = _cycle(P, torque, 200, 600)
    x_m = np.array([s.x_motor_si for s, _ in hist])
    x_l = np.array([s.x_load_si for s, _ in hist])
    v_l = np.array([s.v_load_si for s, _ in hist])
    v_m = np.array([s.v_motor_si for s, _ in hist])
    for axis in range(4):
        turn = int(np.argmax(x_m[:, axis]))
        moving_back = np.nonzero(v_l[turn:, axis] < 0)[0][0] + turn
        motor_travel = x_m[turn, axis] - x_m[moving_back, axis]
        # Within one sample of motor travel of the width; the load holds still meanwhile.
        assert motor_travel == pytest.approx(W[axis], abs=abs(v_m[moving_back, axis]) * DT * 1.01)
        assert np.ptp(x_l[turn + 1 : moving_back, axis]) < 1e-3 * W[axis]


def test_gap_sits_at_plus_half_width_pushing_and_minus_half_width_pulling():
    torque = np.array([0.01, 0.01, 0.01, 1e-3])
    hist = _cycle(P, torque, 200, 600)
    _s_push, o_push = hist[150]
    _s_pull, o_pull = hist[-1]
    assert o_push.engaged.all() and o_pull.engaged.all()
    np.testing.assert_allclose(o_push.gap_si, W / 2, rtol=1e-9)
    np.testing.assert_allclose(o_pull.gap_si, -W / 2, rtol=1e-9)


def test_without_backlash_the_load_follows_the_motor():
    params = dataclasses.replace(P, backlash_si=(0.0,) * 4)
    hist = _cycle(params, np.array([0.01, -0.02, 0.015, 1e-4]), 150)
    for s, _ in hist:
        np.testing.assert_allclose(s.x_motor_si, s.x_load_si, rtol=0, atol=1e-15)


def test_pushing_pair_accelerates_as_one_body_of_motor_plus_load():
    params = dataclasses.replace(P, backlash_si=(0.0,) * 4)
    torque = np.array([0.005, -0.005, 0.005, 1e-3])
    state = leadscrew.init(params)
    for _ in range(1000):
        state, _ = leadscrew.step(params, state, LeadScrewInputs(torque, Z4), DT)
    m_m, b_m, _ = leadscrew.reflected(params)
    r = np.array(params.ratio_si_per_motor_rad)
    force = torque / r - np.sign(torque) * np.array(params.load_friction_si)
    damping = b_m + np.array(params.load_damping_si)
    tau = (m_m + np.array(params.load_mass_si)) / damping
    expected = force / damping * (1 - np.exp(-1.0 / tau))
    np.testing.assert_allclose(state.v_load_si, expected, rtol=2e-3)


def test_reflected_motor_inertia_is_rotor_inertia_over_ratio_squared():
    m_m, _b_m, f_max = leadscrew.reflected(P)
    lead = 2e-3
    assert m_m[0] == pytest.approx(1e-5 * (2 * np.pi / lead) ** 2)
    assert f_max[0] == pytest.approx(0.1 * 2 * np.pi / lead)


def test_motor_torque_saturates():
    state = leadscrew.init(P)
    _, out = leadscrew.step(P, state, LeadScrewInputs(np.array([1.0, -1.0, 0.05, 0.5]), Z4), DT)
    np.testing.assert_allclose(out.motor_torque_nm, [0.1, -0.1, 0.05, 0.1])
    np.testing.assert_array_equal(out.saturated, [True, True, False, True])


def test_stroke_limits_hold_the_load_and_block_the_motor():
    state = leadscrew.init(P)
    torque = np.array([0.1, -0.1, 0.1, -0.1])
    for _ in range(2500):
        state, out = leadscrew.step(P, state, LeadScrewInputs(torque, Z4), DT)
    lo, hi = np.array(P.stroke_min_si), np.array(P.stroke_max_si)
    expected = np.where(torque > 0, hi, lo)
    np.testing.assert_allclose(state.x_load_si, expected)
    np.testing.assert_allclose(state.x_motor_si - state.x_load_si, np.sign(torque) * W / 2, rtol=1e-9)
    assert out.at_stop.all()
    np.testing.assert_array_equal(state.v_motor_si, 0.0)


@settings(deadline=None, max_examples=20)
@given(
    hnp.arrays(float, (80, 4), elements=st.floats(-0.1, 0.1)),
    hnp.arrays(float, (80, 4), elements=st.floats(-5, 5)),
)
def test_gap_never_leaves_the_dead_zone_and_load_never_leaves_the_stroke(torques, loads):
    state = leadscrew.init(P)
    lo, hi = np.array(P.stroke_min_si), np.array(P.stroke_max_si)
    for tau, f in zip(torques, loads, strict=True):
        state, _out = leadscrew.step(P, state, LeadScrewInputs(tau, f * np.array([1, 1, 1, 1e-3])), DT)
        gap = state.x_motor_si - state.x_load_si
        assert np.all(np.abs(gap) <= W / 2 * (1 + 1e-9) + 1e-15)
        assert np.all((state.x_load_si >= lo) & (state.x_load_si <= hi))


def test_load_friction_holds_the_load_against_a_small_external_force():
    state = leadscrew.init(P)
    small = np.array(P.load_friction_si) * 0.5
    for _ in range(500):
        state, _ = leadscrew.step(P, state, LeadScrewInputs(Z4, small), DT)
    np.testing.assert_array_equal(state.x_load_si, leadscrew.init(P).x_load_si)


def test_batched_lead_screws_equal_per_item():
    rng = np.random.default_rng(5)
    n = 6
    widths = rng.uniform(0.5e-4, 2e-4, (n, 4))
    params = dataclasses.replace(P, backlash_si=widths)
    batch = leadscrew.init(params, batch_shape=(n,))
    singles = [leadscrew.init(dataclasses.replace(P, backlash_si=widths[i])) for i in range(n)]
    for _ in range(200):
        tau = rng.normal(0, 0.03, (n, 4))
        batch, out = leadscrew.step(params, batch, LeadScrewInputs(tau, np.zeros((n, 4))), DT)
        for i in range(n):
            p_i = dataclasses.replace(P, backlash_si=widths[i])
            singles[i], o = leadscrew.step(p_i, singles[i], LeadScrewInputs(tau[i], Z4), DT)
            np.testing.assert_allclose(batch.x_load_si[i], singles[i].x_load_si, rtol=0, atol=1e-15)
            np.testing.assert_array_equal(out.engaged[i], o.engaged)


def _as_arrays(params):
    """The same parameters as arrays: unhashable, so :func:`leadscrew.step` takes its array path."""
    return dataclasses.replace(
        params, **{f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)}
    )


@pytest.mark.parametrize(
    "params",
    [
        P,
        dataclasses.replace(P, motor_damping_nm_s_per_rad=(0.0, 1e-5, 0.0, 1e-5), load_damping_si=(0.0,) * 4),
    ],
    ids=["default", "undamped"],
)
def test_float_path_equals_the_array_path(params):
    rng = np.random.default_rng(11)
    arrays = _as_arrays(params)
    lo, hi = np.array(params.stroke_min_si), np.array(params.stroke_max_si)
    state = leadscrew.init(params)
    for k in range(3000):
        if k % 500 == 0:  # a fresh random state, some loads at or beyond a stop
            x_l = rng.uniform(lo - 0.01, hi + 0.01)
            gap = rng.uniform(-0.6, 0.6, 4) * W
            v = rng.normal(0, 0.5, (2, 4))
            state = leadscrew.LeadScrewState(x_l + gap, v[0], x_l, v[1])
        tau = rng.normal(0, 0.08, 4)
        load = rng.normal(0, 3.0, 4) * (rng.random(4) < 0.5)
        fast, fast_out = leadscrew.step(params, state, LeadScrewInputs(tau, load), DT)
        ref, ref_out = leadscrew.step(arrays, state, LeadScrewInputs(tau, load), DT)
        for a, b in zip((*fast, *fast_out), (*ref, *ref_out), strict=True):
            assert a.shape == b.shape and a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)  # the same operations in the same order
        state = fast


def test_float_path_passes_non_finite_commands_like_the_array_path():
    state = leadscrew.init(P)
    tau = np.array([np.nan, np.inf, -np.inf, 0.0])
    fast, fast_out = leadscrew.step(P, state, LeadScrewInputs(tau, Z4), DT)
    ref, ref_out = leadscrew.step(_as_arrays(P), state, LeadScrewInputs(tau, Z4), DT)
    for a, b in zip((*fast, *fast_out), (*ref, *ref_out), strict=True):
        np.testing.assert_array_equal(a, b)
