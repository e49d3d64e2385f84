"""Hydraulic millirobot: eq. (4.1) numbers, the delay line, the ~6 Hz bandwidth, the joint ranges."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from console.plant import delay_line, hydraulics
from console.plant.hydraulics import (
    NYLON_11_THICK,
    PA_PER_PSI,
    PTFE_MODULUS_RANGE_PA,
    PTFE_THIN,
    HydraulicParams,
)

P = HydraulicParams()


def _speed(section):
    return float(
        hydraulics.wave_speed_m_per_s(
            P.bulk_modulus_pa, P.density_kg_per_m3, section.d_over_t, section.youngs_modulus_pa
        )
    )


def test_wave_speed_thick_nylon_section_is_31_4_m_per_s():
    assert _speed(NYLON_11_THICK) == pytest.approx(31.4, abs=0.05)


@pytest.mark.parametrize(("modulus_psi", "speed"), [(33e3, 314.0), (65e3, 432.0)])
def test_wave_speed_thin_ptfe_section_spans_314_to_432_m_per_s(modulus_psi, speed):
    section = dataclasses.replace(PTFE_THIN, youngs_modulus_pa=modulus_psi * PA_PER_PSI)
    assert _speed(section) == pytest.approx(speed, rel=0.005)


def test_wave_speed_rigid_tube_is_the_speed_of_sound_in_water():
    rigid = hydraulics.wave_speed_m_per_s(2.2e9, 1000.0, 3.5, 1e30)
    assert rigid == pytest.approx(math.sqrt(2.2e9 / 1000.0))


def test_thick_section_delay_matches_report_28_6_ms():
    assert hydraulics.section_delay_s(P, NYLON_11_THICK) == pytest.approx(28.6e-3, rel=0.01)


@pytest.mark.parametrize(
    ("modulus_pa", "report_s"), list(zip(PTFE_MODULUS_RANGE_PA, (1.6e-3, 1.3e-3), strict=True))
)
def test_thin_section_delay_matches_report_1_3_to_1_6_ms(modulus_pa, report_s):
    section = dataclasses.replace(PTFE_THIN, youngs_modulus_pa=modulus_pa)
    # No single tube length meets both ends exactly (module docstring): within 6 % of each.
    assert hydraulics.section_delay_s(P, section) == pytest.approx(report_s, rel=0.06)


@pytest.mark.parametrize("modulus_pa", [*PTFE_MODULUS_RANGE_PA, PTFE_THIN.youngs_modulus_pa])
def test_total_delay_lands_in_measured_32_to_38_ms(modulus_pa):
    thin = dataclasses.replace(PTFE_THIN, youngs_modulus_pa=modulus_pa)
    params = dataclasses.replace(P, sections=(NYLON_11_THICK, thin))
    assert 32e-3 <= hydraulics.transmission_delay_s(params) <= 38e-3


def test_total_delay_without_viscous_term_is_the_sum_of_the_reports_estimates():
    params = dataclasses.replace(P, viscous_bladder_delay_s=0.0)
    assert hydraulics.transmission_delay_s(params) == pytest.approx(28.6e-3 + 1.45e-3, abs=0.3e-3)


def test_delay_in_samples_at_1_khz_is_35():
    assert hydraulics.delay_samples(P, 1e-3) == 35


def test_bandwidth_continuous_is_table_2_2_six_hz():
    assert hydraulics.bandwidth_hz(P) == pytest.approx(6.0, rel=1e-6)


@pytest.mark.parametrize("dt_s", [1e-3, 2e-3, 5e-3])
def test_bandwidth_of_sampled_model_with_delay_is_between_5_and_7_hz(dt_s):
    bw = hydraulics.bandwidth_hz(P, dt_s)
    assert 5.0 <= bw <= 7.0
    assert bw >= 5.0  # the design goal of table 2.1


def test_frequency_response_phase_includes_the_delay():
    f = 2.0
    h = hydraulics.frequency_response(P, np.array(f))
    expected = -2 * np.pi * f * hydraulics.transmission_delay_s(P) - np.arctan(
        2 * np.pi * f * P.lag_time_constant_s
    )
    assert np.angle(h) == pytest.approx(expected)


def test_sampled_response_matches_simulated_sinusoid():
    dt, f = 1e-3, 4.0
    params = dataclasses.replace(P, position_min_si=(-10.0,) * 3, position_max_si=(10.0,) * 3)
    state = hydraulics.init(params, dt, np.zeros(3))
    k = np.arange(4000)
    u = np.sin(2 * np.pi * f * k * dt)
    ys = []
    for uk in u:
        state, out = hydraulics.step(params, state, np.full(3, uk), dt)
        ys.append(out.position_si[0])
    y = np.array(ys)[2000:]
    h = hydraulics.frequency_response(params, np.array(f), dt)
    predicted = np.abs(h) * np.sin(2 * np.pi * f * k[2000:] * dt + np.angle(h))
    assert np.max(np.abs(y - predicted)) < 1e-6


def test_delay_line_delays_a_step_by_exactly_n_samples():
    n = 35
    state = delay_line.delay_init((3,), n)
    out = []
    for k in range(100):
        state, y = delay_line.delay_step(state, np.full(3, 1.0 if k >= 10 else 0.0))
        out.append(y[0])
    out = np.array(out)
    assert np.all(out[: 10 + n] == 0.0) and np.all(out[10 + n :] == 1.0)


@given(st.integers(0, 20), st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=60))
def test_delay_line_output_is_input_shifted(n, values):
    state = delay_line.delay_init((), n, fill=-7.0)
    out = []
    for v in values:
        state, y = delay_line.delay_step(state, np.array(v))
        out.append(float(y))
    expected = ([-7.0] * n + list(values))[: len(values)]
    assert out == expected


def test_hydraulic_step_response_starts_after_the_delay_and_reaches_63_percent_at_tau():
    dt = 1e-3
    n = hydraulics.delay_samples(P, dt)
    state = hydraulics.init(P, dt, np.zeros(3))
    target = np.array([0.3, 0.5, 4e-3])
    pos = []
    for _ in range(300):
        state, out = hydraulics.step(P, state, target, dt)
        pos.append(out.position_si)
    pos = np.array(pos)
    assert np.all(pos[:n] == 0.0) and np.all(pos[n] > 0)
    tau_samples = round(P.lag_time_constant_s / dt)
    frac = pos[n + tau_samples - 1] / target
    assert frac == pytest.approx(np.full(3, 1 - math.exp(-tau_samples * dt / P.lag_time_constant_s)))
    assert frac == pytest.approx(np.full(3, 1 - math.exp(-1)), abs=0.02)


def test_hydraulic_positions_stay_within_table_ranges():
    dt = 1e-3
    state = hydraulics.init(P, dt)
    big = np.array([3.0, -5.0, 0.05])
    for _ in range(500):
        state, out = hydraulics.step(P, state, big, dt)
    assert out.position_si == pytest.approx([math.radians(45), -math.radians(142.5), 8e-3])
    assert out.at_stop.all()
    lo, hi = np.array(P.position_min_si), np.array(P.position_max_si)
    assert np.degrees(hi - lo)[:2] == pytest.approx([90.0, 285.0])


def test_rate_limit_bounds_the_speed():
    dt = 1e-3
    params = dataclasses.replace(P, rate_limit_si=hydraulics.TABLE_2_3_RATE_LIMIT_SI)
    state = hydraulics.init(params, dt, np.zeros(3))
    prev = state.position_si
    for _ in range(200):
        state, out = hydraulics.step(params, state, np.array([0.7, 2.0, 8e-3]), dt)
        assert np.all(np.abs(out.position_si - prev) <= np.array(params.rate_limit_si) * dt + 1e-15)
        prev = out.position_si


def test_batched_hydraulics_equal_per_item():
    dt = 1e-3
    rng = np.random.default_rng(3)
    commands = rng.uniform(-0.5, 0.5, (60, 5, 3)) * np.array([1.0, 1.0, 0.01]) + np.array([0, 0, 4e-3])
    batch = hydraulics.init(P, dt, batch_shape=(5,))
    singles = [hydraulics.init(P, dt) for _ in range(5)]
    for u in commands:
        batch, out = hydraulics.step(P, batch, u, dt)
        for i in range(5):
            singles[i], o = hydraulics.step(P, singles[i], u[i], dt)
            np.testing.assert_array_equal(out.position_si[i], o.position_si)


@pytest.mark.parametrize("rate_limit", [(math.inf,) * 3, hydraulics.TABLE_2_3_RATE_LIMIT_SI])
def test_float_path_equals_the_array_path(rate_limit):
    dt = 1e-3
    params = dataclasses.replace(P, rate_limit_si=rate_limit)
    # Array-valued stops make the parameters unhashable: step takes its array path.
    arrays = dataclasses.replace(
        params,
        position_min_si=np.array(params.position_min_si),
        position_max_si=np.array(params.position_max_si),
    )
    rng = np.random.default_rng(13)
    fast = ref = hydraulics.init(params, dt)
    for _ in range(2000):
        u = rng.uniform(-1.5, 1.5, 3) * np.array([1.0, 2.0, 0.01])
        fast, fast_out = hydraulics.step(params, fast, u, dt)
        ref, ref_out = hydraulics.step(arrays, ref, u, dt)
        np.testing.assert_array_equal(fast.position_si, ref.position_si)
        np.testing.assert_array_equal(fast_out.at_stop, ref_out.at_stop)
        np.testing.assert_array_equal(fast.in_flight.buffer, ref.in_flight.buffer)


@pytest.mark.parametrize("dt", [1e-3, 0.2])  # 35 samples of delay, and none
@pytest.mark.parametrize("rate_limit", [(math.inf,) * 3, hydraulics.TABLE_2_3_RATE_LIMIT_SI])
def test_step_lists_equals_the_array_step_and_keeps_the_delay_line_layout(rate_limit, dt):
    params = dataclasses.replace(P, rate_limit_si=rate_limit)
    rng = np.random.default_rng(14)
    ref = hydraulics.init(params, dt, np.array([0.1, -0.2, 0.003]))
    in_flight = [tuple(c) for c in ref.in_flight.buffer.T.tolist()]
    head, position = ref.in_flight.head, tuple(ref.position_si.tolist())
    assert len(in_flight) == hydraulics.delay_samples(params, dt)
    for _ in range(500):
        u = tuple((rng.uniform(-1.5, 1.5, 3) * np.array([1.0, 2.0, 0.01])).tolist())
        ref, ref_out = hydraulics.step(params, ref, np.array(u), dt)
        head, position, at_stop = hydraulics.step_lists(params, in_flight, head, position, u, dt)
        assert position == tuple(ref.position_si.tolist())
        assert at_stop == tuple(ref_out.at_stop.tolist())
        assert head == ref.in_flight.head
        buffer = np.array(in_flight).T.reshape(ref.in_flight.buffer.shape)  # (3, N), also for N = 0
        np.testing.assert_array_equal(buffer, ref.in_flight.buffer)
    arrays = dataclasses.replace(params, position_min_si=np.array(params.position_min_si))
    assert hydraulics.step_lists(arrays, in_flight, head, position, u, dt) is None
