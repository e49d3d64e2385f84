"""Sampled virtual wall: Colgate's passivity bound and the sampled-loop stability bound (golden values)."""

import numpy as np
import pytest

from console.teleop import virtual_wall as vw


def test_colgate_bound_b_over_kt_half():
    """Colgate & Schenkel 1997: passive iff b > K T / 2 + |B|; b = 1 N s/m, T = 1 ms: K_max = 2000 N/m."""
    assert vw.colgate_kmax(1.0, 0.0, 1e-3) == pytest.approx(2000.0)
    assert vw.colgate_passive(1.0, 1999.0, 0.0, 1e-3)
    assert not vw.colgate_passive(1.0, 2001.0, 0.0, 1e-3)
    # Wall damping costs passivity margin, whatever its sign.
    assert not vw.colgate_passive(1.0, 1500.0, 0.5, 1e-3)
    assert not vw.colgate_passive(1.0, 1500.0, -0.5, 1e-3)


@pytest.mark.parametrize(
    ("b_wall", "delay", "k_max", "rel"),
    [
        (0.0, 0, 2000.0, 0.001),  # 2 (b + B) / T
        (1.0, 0, 4000.0, 0.002),  # ~ 2 (b + B) / T
        (0.0, 1, 667.0, 0.002),  # ~ 2 b / ((1 + 2d) T)
        (0.0, 2, 400.0, 0.002),
        (0.0, 5, 182.0, 0.002),
    ],
)
def test_sampled_wall_stability_bound(b_wall, delay, k_max, rel):
    """Plant 1/(m s^2 + b s) under ZOH, H(z) = K + B (1 - z^-1)/T, d extra samples; m = 1, b = 1, T = 1 ms."""
    assert vw.sampled_wall_kmax(1.0, 1.0, b_wall, 1e-3, delay) == pytest.approx(k_max, rel=rel)


def _wall_response(k: float, n: int = 20000) -> np.ndarray:
    """Time-domain run of the sampled loop (differential check of the eigenvalue bound)."""
    a = vw.wall_loop_matrix(1.0, 1.0, k, 0.0, 1e-3, 1)
    state = np.zeros(a.shape[0])
    state[1] = 0.1  # hit the wall at 0.1 m/s
    xs = []
    for _ in range(n):
        state = a @ state
        xs.append(state[0])
    return np.abs(np.array(xs))


def test_time_domain_wall_decays_below_and_grows_above_the_bound():
    k_max = vw.sampled_wall_kmax(1.0, 1.0, 0.0, 1e-3, 1)
    below, above = _wall_response(0.95 * k_max), _wall_response(1.05 * k_max)
    assert below[-2000:].max() < below[:2000].max()
    assert above[-2000:].max() > above[:2000].max()
