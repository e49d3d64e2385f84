"""Eq. (6.4) is one function (console.plant.tissue.spring_n): the 6-DOF world's contact and the batched
1-DOF sweeps call it, so a change of the tissue law reaches both. Each path is called as it runs, with the
same numbers, and must give the law's values."""

from __future__ import annotations

import numpy as np
import pytest

from console.plant import tissue
from console.sim.onedof import OneDofPlant, simulate

RNG = np.random.default_rng(3)
PEN = np.concatenate([RNG.uniform(-0.01, 0.01, 200), [0.0, -0.0, 1e-9, np.nan]])
RATE = np.concatenate([RNG.uniform(-2.0, 2.0, 200), [0.0, 1.0, -5.0, 0.0]])
K, B = 3000.0, 4.0


def law(pen, rate, k=K, b=B):
    return np.array([tissue.spring_n(float(x), float(r), k, b) for x, r in zip(pen, rate, strict=True)])


def test_the_arrays_and_the_compiled_form_are_the_law():
    expected = law(PEN, RATE)
    arrays = tissue.spring_force_n(PEN, tissue.TissueParams(K, B), RATE)
    assert np.array_equal(arrays, expected, equal_nan=True)
    pairs = list(zip(PEN.tolist(), RATE.tolist(), strict=True))
    compiled = [tissue.spring_compiled(x, r, K, B) for x, r in pairs]
    assert np.array_equal(compiled, expected, equal_nan=True)
    assert np.nanmin(expected) >= 0.0  # it only pushes


def test_the_6dof_contact_is_the_law_along_the_normal():
    normal = np.array([0.0, 0.6, -0.8])
    plane = tissue.Plane(point_m=[0.0, 0.0, 0.1], normal=normal)
    params = tissue.TissueParams(K, B)
    for x, r in zip(PEN[:50], RATE[:50], strict=True):
        tip = np.array([0.0, 0.0, 0.1]) - x * normal  # penetration x
        v = -r * normal  # penetration rate r
        c = tissue.contact(plane, params, tip, v)
        assert float(c.force_n @ normal) == pytest.approx(tissue.spring_n(x, r, K, B), rel=1e-12, abs=1e-12)


def test_the_1dof_sweep_records_the_law_of_its_own_states():
    """The sweep's recorded tissue force is eq. (6.4) of its recorded slave state, sample by sample."""
    k = np.geomspace(500.0, 2e4, 6)[:, None]
    plant = OneDofPlant(k_env_n_per_m=k, x_wall_m=0.01, b_env_n_s_per_m=2.0)
    x_d = 0.03 * np.sin(np.arange(800) / 120.0)[:, None]
    r = simulate("kff", plant=plant, n_steps=800, x_d=x_d, delay_fwd=5, delay_bwd=5)
    expected = tissue.spring_batch(r.x_s - 0.01, r.v_s, k, 2.0)
    assert np.array_equal(r.f_e, expected)
    assert np.count_nonzero(r.f_e) > 100  # the run pressed on the tissue
