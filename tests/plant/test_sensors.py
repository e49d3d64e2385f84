"""Hall-effect sensors with their quadratic characteristic (fig. 4.1), its compensation, encoders."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from console.plant import sensors
from console.plant.sensors import YAW_SENSOR, HallCharacteristic, HallSensorParams

RANGE = np.linspace(-math.pi / 4, math.pi / 4, 1001)
PARAMS = HallSensorParams(YAW_SENSOR)


def _calibrate(rng, n_points=5):
    angles = np.linspace(-math.pi / 4, math.pi / 4, n_points)
    return sensors.fit_hall(angles, sensors.hall_voltage(PARAMS, angles, rng), -math.pi / 4, math.pi / 4)


def test_compensation_recovers_the_angle_within_half_a_degree_with_noise_and_adc():
    rng = np.random.default_rng(7)
    fitted = _calibrate(rng)
    estimate = sensors.hall_angle(fitted, sensors.hall_voltage(PARAMS, RANGE, rng))
    assert np.max(np.abs(estimate - RANGE)) < math.radians(0.5)


def test_linear_reading_of_the_quadratic_sensor_is_off_by_degrees():
    v = sensors.hall_voltage(PARAMS, RANGE)
    linear = (v - YAW_SENSOR.a0_v) / YAW_SENSOR.a1_v_per_rad
    assert np.max(np.abs(linear - RANGE)) > math.radians(5)


def test_least_squares_fit_of_three_exact_points_recovers_the_characteristic():
    exact = dataclasses.replace(PARAMS, adc_step_v=0.0)
    angles = np.array([-0.7, 0.1, 0.6])
    fitted = sensors.fit_hall(angles, sensors.hall_voltage(exact, angles))
    assert (fitted.a0_v, fitted.a1_v_per_rad, fitted.a2_v_per_rad2) == pytest.approx((2.5, 1.6, 0.35))
    assert (fitted.angle_min_rad, fitted.angle_max_rad) == (-0.7, 0.6)


monotone = st.tuples(
    st.floats(-3, 3), st.floats(0.2, 3) | st.floats(-3, -0.2), st.floats(-1, 1), st.floats(-1, 1)
)


@given(monotone, st.floats(0, 1))
def test_inverse_of_any_monotone_quadratic_returns_the_angle(coeffs, frac):
    a0, a1, a2, lo = coeffs
    hi = lo + 0.5
    slopes = [a1 + 2 * a2 * lo, a1 + 2 * a2 * hi]
    assume(min(slopes) * max(slopes) > 0 and min(abs(s) for s in slopes) > 0.05)
    char = HallCharacteristic(a0, a1, a2, lo, hi)
    theta = lo + frac * (hi - lo)
    v = a0 + a1 * theta + a2 * theta**2
    assert float(sensors.hall_angle(char, np.array(v))) == pytest.approx(theta, abs=1e-9)


def test_inverse_picks_the_branch_of_the_range_away_from_zero():
    # V = theta^2 - theta on [1, 2]: increasing there, though its slope at 0 is negative.
    char = HallCharacteristic(0.0, -1.0, 1.0, 1.0, 2.0)
    theta = np.linspace(1.0, 2.0, 11)
    np.testing.assert_allclose(sensors.hall_angle(char, theta**2 - theta), theta, atol=1e-12)


def test_non_monotone_characteristic_is_rejected():
    with pytest.raises(ValueError, match="monotone"):
        HallCharacteristic(0.0, 0.0, 1.0, -1.0, 1.0)


def test_fit_needs_three_points():
    with pytest.raises(ValueError, match=">= 3"):
        sensors.fit_hall([0.0, 0.1], [1.0, 1.2])


def test_noise_comes_only_from_the_given_generator():
    a = sensors.hall_voltage(PARAMS, RANGE, np.random.default_rng(1))
    b = sensors.hall_voltage(PARAMS, RANGE, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sensors.hall_voltage(PARAMS, RANGE), sensors.hall_voltage(PARAMS, RANGE))
    assert not np.array_equal(a, sensors.hall_voltage(PARAMS, RANGE))


def test_adc_output_is_a_multiple_of_its_step():
    v = sensors.hall_voltage(PARAMS, RANGE) / PARAMS.adc_step_v
    np.testing.assert_allclose(v, np.round(v), atol=1e-9)


@given(st.floats(-20, 20), st.sampled_from([500, 2000, 4096]))
def test_encoder_reads_within_one_count_below_the_true_angle(theta, cpr):
    read = float(sensors.encoder_angle(np.array(theta), cpr))
    resolution = 2 * math.pi / cpr
    assert read <= theta + 1e-12
    assert theta - read < resolution + 1e-12


def test_encoder_counts_are_integers_of_the_resolution():
    counts = sensors.encoder_counts(np.array([0.0, 2 * math.pi, -1e-9]), 1000)
    np.testing.assert_array_equal(counts, [0, 1000, -1])
    assert counts.dtype == np.int64
