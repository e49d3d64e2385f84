"""Joint PID of section 4.2: anti-windup against a naive integrator, dead-band against backlash."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from console.plant import leadscrew, pid
from console.plant._integrate import mass_damper_zoh
from console.plant.pid import PIDParams

DT = 1e-3


VARIANTS = ("anti-windup", "naive", "clamp-only", "conditional-only")
INF = math.inf
# One batch, one configuration per row: (integrator clamp, conditional integration).
WINDUP = PIDParams(
    kp=40.0,
    ki=40.0,
    kd=10.0,
    derivative_filter_s=5e-3,
    output_min_si=-5.0,
    output_max_si=5.0,
    integrator_limit_si=np.array([5.0, INF, 5.0, INF]),
    conditional_integration=np.array([True, False, False, True]),
)


@functools.cache
def _blocked_step_responses(block_s=3.0, total_s=8.0):
    """1 kg, 1 N s/m mass told to go to 1 m but held at 0.2 m by an obstacle for ``block_s``.

    Rows are ``VARIANTS``; returns positions ``(n_samples, 4)``.
    """
    x, v = np.zeros(4), np.zeros(4)
    state = pid.init(x)
    xs = []
    for k in range(int(total_s / DT)):
        state, out = pid.step(WINDUP, state, np.ones(4), x, DT)
        x, v = mass_damper_zoh(x, v, out.u_si, 1.0, 1.0, DT)
        if k * DT < block_s:
            v = np.where(x > 0.2, 0.0, v)
            x = np.minimum(x, 0.2)
        xs.append(x)
    return np.array(xs)


def _overshoot(variant):
    return _blocked_step_responses()[:, VARIANTS.index(variant)].max() - 1.0


def test_anti_windup_bounds_the_overshoot_after_a_long_saturation():
    assert _overshoot("anti-windup") < 0.15
    assert _blocked_step_responses()[-1, 0] == pytest.approx(1.0, abs=2e-3)


def test_naive_integrator_winds_up_and_overshoots_far():
    assert _overshoot("naive") > 1.0
    assert _overshoot("naive") > 10 * _overshoot("anti-windup")


@pytest.mark.parametrize("variant", ["clamp-only", "conditional-only"])
def test_each_anti_windup_measure_alone_beats_the_naive_integrator(variant):
    assert _overshoot(variant) + 1.0 < 0.5 * (_overshoot("naive") + 1.0)


def test_batched_variants_equal_a_single_naive_run():
    naive = dataclasses.replace(WINDUP, integrator_limit_si=INF, conditional_integration=False)
    x, v = 0.0, 0.0
    state = pid.init(np.array(x))
    for k in range(4000):
        state, out = pid.step(naive, state, np.array(1.0), np.array(x), DT)
        x, v = mass_damper_zoh(x, v, out.u_si, 1.0, 1.0, DT)
        if k * DT < 3.0 and x > 0.2:
            x, v = 0.2, 0.0
    assert x == pytest.approx(_blocked_step_responses()[3999, 1], abs=1e-12)


def test_derivative_on_measurement_gives_no_kick_on_a_setpoint_step():
    params = PIDParams(kp=2.0, kd=50.0)
    state = pid.init(np.array(0.0))
    _, out = pid.step(params, state, np.array(1.0), np.array(0.0), DT)
    assert out.u_si == pytest.approx(2.0)


def test_filtered_derivative_settles_to_minus_kd_times_the_slope():
    params = PIDParams(kp=0.0, kd=3.0, derivative_filter_s=0.01)
    state = pid.init(np.array(0.0))
    for k in range(1, 200):
        state, out = pid.step(params, state, np.array(0.0), np.array(0.5 * k * DT), DT)
    assert out.u_si == pytest.approx(-1.5, rel=1e-6)


@settings(max_examples=40)
@given(
    hnp.arrays(float, (40, 3), elements=st.floats(-10, 10)),
    hnp.arrays(float, (40, 3), elements=st.floats(-10, 10)),
)
def test_output_and_integrator_stay_within_their_limits(setpoints, measurements):
    params = PIDParams(
        kp=3.0, ki=50.0, kd=0.1, output_min_si=-2.0, output_max_si=1.0, integrator_limit_si=0.5
    )
    state = pid.init(np.zeros(3))
    for r, y in zip(setpoints, measurements, strict=True):
        state, out = pid.step(params, state, r, y, DT)
        assert np.all((out.u_si >= -2.0) & (out.u_si <= 1.0))
        assert np.all(np.abs(state.integral_si) <= 0.5)


@given(st.floats(-1, 1), st.floats(0, 0.5))
def test_deadband_is_zero_inside_and_shrinks_the_error_outside(e, w):
    """The law's error after the dead-band, as one axis and as a batch of two (the compiled path)."""
    params = PIDParams(kp=1.0, ki=0.0, kd=0.0, output_min_si=-10.0, output_max_si=10.0, deadband_si=w)
    _, one = pid.step(params, pid.init(np.zeros(1)), np.array([e]), np.zeros(1), DT)
    _, batch = pid.step(params, pid.init(np.zeros((2, 1))), np.full((2, 1), e), np.zeros((2, 1)), DT)
    assert np.all(batch.error_si == one.error_si[0])
    out = float(one.error_si[0])
    if abs(e) <= w:
        assert out == 0.0
    else:
        assert out == pytest.approx(e - math.copysign(w, e))
        assert abs(out) <= abs(e) and math.copysign(1, out) == math.copysign(1, e)


def test_batched_pid_equals_per_item():
    rng = np.random.default_rng(6)
    kp = rng.uniform(1, 5, (4, 3))
    params = PIDParams(kp=kp, ki=2.0, kd=0.3, derivative_filter_s=2e-3, output_min_si=-1, output_max_si=1)
    batch = pid.init(np.zeros((4, 3)))
    singles = [pid.init(np.zeros(3)) for _ in range(4)]
    for _ in range(50):
        r, y = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
        batch, out = pid.step(params, batch, r, y, DT)
        for i in range(4):
            singles[i], o = pid.step(dataclasses.replace(params, kp=kp[i]), singles[i], r[i], y[i], DT)
            np.testing.assert_allclose(out.u_si[i], o.u_si, rtol=0, atol=1e-15)


# --- Dead-band against backlash (section 4.2) -----------------------------------------------------------


# Rows: (backlash, dead-band) per configuration, all on the t_p3 axis; run as one batch.
SCREW_CASES = ((0.0, 0.0), (1e-4, 0.0), (1e-4, 2.5e-5), (1e-4, 5e-5), (1e-4, 1e-4))


@functools.cache
def _screws_under_pid(seconds=6.0):
    """The lead screws under PID on their load position, 1 mm step; error and velocity of t_p3 per case."""
    base = leadscrew.LeadScrewParams()
    n = len(SCREW_CASES)
    backlash = np.tile(np.array(base.backlash_si), (n, 1))
    backlash[:, 0] = [b for b, _ in SCREW_CASES]
    deadband = np.zeros((n, 4))
    deadband[:, 0] = [d for _, d in SCREW_CASES]
    params = dataclasses.replace(base, backlash_si=backlash)
    ctrl = PIDParams(
        kp=100.0,
        ki=200.0,
        kd=1.4,
        derivative_filter_s=2e-3,
        output_min_si=-0.1,
        output_max_si=0.1,
        integrator_limit_si=0.05,
        deadband_si=deadband,
    )
    state = leadscrew.init(params, batch_shape=(n,))
    target = state.x_load_si + np.array([1e-3, 0, 0, 0])
    cstate = pid.init(state.x_load_si)
    err, vel = [], []
    for _ in range(int(seconds / DT)):
        cstate, out = pid.step(ctrl, cstate, target, state.x_load_si, DT)
        state, _ = leadscrew.step(params, state, leadscrew.LeadScrewInputs(out.u_si, np.zeros((n, 4))), DT)
        err.append(state.x_load_si[:, 0] - target[:, 0])
        vel.append(state.v_load_si[:, 0])
    return np.array(err), np.array(vel)


def _screw_under_pid(backlash_m, deadband_m):
    err, vel = _screws_under_pid()
    i = SCREW_CASES.index((backlash_m, deadband_m))
    return err[:, i], vel[:, i]


def _reversals(v):
    s = np.sign(v[np.abs(v) > 1e-9])
    return int(np.count_nonzero(np.diff(s)))


def test_backlash_makes_the_pid_loop_hunt_without_a_deadband():
    err, vel = _screw_under_pid(1e-4, 0.0)
    late_err, late_vel = err[-3000:], vel[-3000:]
    assert np.ptp(late_err) > 5e-5  # a limit cycle of the order of the backlash
    assert _reversals(late_vel) >= 20


def test_same_loop_without_backlash_settles():
    err, vel = _screw_under_pid(0.0, 0.0)
    assert np.ptp(err[-3000:]) < 1e-7 and _reversals(vel[-3000:]) == 0


@pytest.mark.parametrize("deadband_m", [2.5e-5, 5e-5, 1e-4])
def test_deadband_stops_the_limit_cycle_within_the_band(deadband_m):
    err, vel = _screw_under_pid(1e-4, deadband_m)
    assert np.all(np.abs(vel[-3000:]) < 1e-9)  # at rest (round-off only)
    assert np.ptp(err[-3000:]) < 1e-9
    assert abs(err[-1]) <= deadband_m


def _as_arrays(params):
    """The same parameters as arrays: unhashable, so :func:`pid.step` takes its array path."""
    fields = dataclasses.fields(params)
    return dataclasses.replace(params, **{f.name: np.asarray(getattr(params, f.name)) for f in fields})


@pytest.mark.parametrize("feedforward", ["none", "scalar", "array"])
def test_float_path_equals_the_array_path(feedforward):
    rng = np.random.default_rng(12)
    for trial in range(20):
        params = PIDParams(
            kp=tuple(rng.uniform(0, 300, 4)),
            ki=tuple(rng.uniform(0, 1500, 4)) if trial % 2 else 40.0,
            kd=tuple(rng.uniform(0, 5, 4)),
            derivative_filter_s=(0.0, 2e-3, 1e-2, 0.0) if trial % 3 else 2e-3,
            output_min_si=-0.1,
            output_max_si=(0.1, 0.05, math.inf, 0.2),
            integrator_limit_si=tuple(rng.uniform(0.01, 0.1, 4)) if trial % 2 else math.inf,
            conditional_integration=(True, False, True, False) if trial % 2 else True,
            deadband_si=tuple(rng.uniform(0, 1e-3, 4)),
        )
        arrays = _as_arrays(params)
        state = pid.PIDState(*rng.normal(0, 0.05, (3, 4)))
        for _ in range(100):
            r, y = rng.normal(0, 1e-3, 4), rng.normal(0, 1e-3, 4)
            ff = {"none": 0.0, "scalar": float(rng.normal(0, 0.01)), "array": rng.normal(0, 0.01, 4)}[
                feedforward
            ]
            fast, fast_out = pid.step(params, state, r, y, DT, ff)
            ref, ref_out = pid.step(arrays, state, r, y, DT, ff)
            for a, b in zip((*fast, *fast_out), (*ref, *ref_out), strict=True):
                assert a.shape == b.shape and a.dtype == b.dtype
                np.testing.assert_array_equal(a, b)  # the same operations in the same order
                np.testing.assert_array_equal(np.signbit(a), np.signbit(b))  # -0.0 of the dead-band too
            state = fast


def test_float_path_passes_non_finite_values_like_the_array_path():
    params = PIDParams(
        kp=2.0, ki=1.0, deadband_si=(0.0, 1e-3, 0.0, 1e-3), output_min_si=-1.0, output_max_si=1.0
    )
    state = pid.init(np.zeros(4))
    r = np.array([np.nan, np.inf, -np.inf, 0.0])
    y = np.array([0.0, 0.0, 1.0, np.nan])
    fast = pid.step(params, state, r, y, DT)
    ref = pid.step(_as_arrays(params), state, r, y, DT)
    for a, b in zip((*fast[0], *fast[1]), (*ref[0], *ref[1]), strict=True):
        np.testing.assert_array_equal(a, b)
