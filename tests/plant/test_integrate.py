"""The zero-order-hold mass-damper: scalar parameters (the loop's fast path) equal the array path."""

from __future__ import annotations

import numpy as np
import pytest

from console.plant._integrate import mass_damper_zoh, mass_damper_zoh_floats

DT = 1e-3


@pytest.mark.parametrize("damping", [0.0, 1e-9, 5.0, 2e3])
def test_scalar_parameters_equal_array_parameters(damping):
    rng = np.random.default_rng(15)
    for _ in range(200):
        x, v, f = rng.normal(0, 0.1, (3, 3))
        mass = float(rng.uniform(0.05, 2.0))
        fast = mass_damper_zoh(x, v, f, mass, damping, DT)
        ref = mass_damper_zoh(x, v, f, np.full(3, mass), np.full(3, damping), DT)
        for a, b in zip(fast, ref, strict=True):
            assert a.shape == b.shape == (3,)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)


@pytest.mark.parametrize("damping", [0.0, 1e-9, 5.0, 2e3])
def test_float_lists_are_bit_identical_to_the_scalar_array_path(damping):
    rng = np.random.default_rng(16)
    for _ in range(200):
        x, v, f = rng.normal(0, 0.1, (3, 3))
        mass = float(rng.uniform(0.05, 2.0))
        ref = mass_damper_zoh(x, v, f, mass, damping, DT)
        fast = mass_damper_zoh_floats(x.tolist(), v.tolist(), f.tolist(), mass, damping, DT)
        for a, b in zip(fast, ref, strict=True):
            assert a == b.tolist()


def test_zero_damping_is_free_flight():
    x, v = mass_damper_zoh(np.zeros(3), np.ones(3), np.full(3, 2.0), 0.5, 0.0, DT)
    np.testing.assert_allclose(v, 1.0 + 4.0 * DT, rtol=1e-15)
    np.testing.assert_allclose(x, DT + 0.5 * 4.0 * DT**2, rtol=1e-12)
