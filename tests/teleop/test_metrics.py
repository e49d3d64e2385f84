"""Task metrics (report 5.2.2): completion time, peak force, sum F^2 dt, errors as events, RMS, energy."""

import numpy as np
import pytest

from console.teleop import metrics as met

KEYS = {
    "completion_time_s",
    "peak_force_n",
    "sum_sq_force_n2_s",
    "errors",
    "position_rms_m",
    "force_rms_n",
    "passivity_energy_j",
}


def test_errors_count_excursions_not_samples():
    f = np.array([0, 1, 6, 7, 6, 1, 0, 8, 9, 2, 6, 0], dtype=float)
    assert met.error_count(f, force_limit_n=5.0) == 3
    # Dropped contacts: touching (> 0.5 N) from sample 1 to 5, again 7-10: one drop between them, one at the
    # end; the free start is not a drop.
    assert met.error_count(f, force_limit_n=np.inf, contact_threshold_n=0.5) == 2


def test_count_events_counts_a_mask_true_from_the_start_once():
    assert met.count_events(np.array([True, True, False, True])) == 2
    assert met.count_events(np.zeros(5, dtype=bool)) == 0


def test_completion_time_is_when_the_error_settles_for_good():
    t = np.arange(10) * 0.1
    err = np.array([5, 3, 0.5, 2, 0.4, 0.3, 0.2, 0.1, 0.0, 0.0])
    assert met.completion_time_s(t, err, tol=1.0) == pytest.approx(0.4)
    assert np.isnan(met.completion_time_s(t, np.full(10, 2.0), tol=1.0))
    assert met.completion_time_s(t, np.zeros(10), tol=1.0) == 0.0


def test_sum_of_squared_forces_and_peak():
    f = np.array([1.0, -2.0, 3.0])
    assert met.sum_sq_force_n2_s(f, 0.01) == pytest.approx(0.14)
    assert met.peak_force_n(f) == 3.0


def test_time_is_axis_zero_and_the_rest_is_kept():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(100, 4, 2))  # time, batch, axes
    m = met.task_metrics(np.arange(100) * 1e-3, f, position_error=f, force_error=f, energy=f)
    assert KEYS <= set(m)
    for key in KEYS - {"completion_time_s"}:
        assert m[key].shape == (4, 2), key
    np.testing.assert_allclose(m["force_rms_n"], np.sqrt(np.mean(f**2, axis=0)))


def test_vector_mode_takes_norms_over_the_last_axis():
    f = np.zeros((10, 3))
    f[:, 0], f[:, 1] = 3.0, 4.0
    m = met.task_metrics(np.arange(10) * 0.1, f, position_error=f, vector=True)
    assert m["peak_force_n"] == pytest.approx(5.0)
    assert m["sum_sq_force_n2_s"] == pytest.approx(25.0 * 10 * 0.1)
    assert m["position_rms_m"] == pytest.approx(5.0)


def test_passivity_energy_is_final_and_minimum():
    e = np.array([0.0, -0.2, 0.5, 0.3])
    m = met.task_metrics(np.arange(4) * 1.0, np.zeros(4), energy=e)
    assert m["passivity_energy_j"] == pytest.approx(0.3)
    assert m["passivity_energy_min_j"] == pytest.approx(-0.2)
    assert np.isnan(met.task_metrics(np.arange(4) * 1.0, np.zeros(4))["position_rms_m"])
