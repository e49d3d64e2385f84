"""How stiff a sampled wall can be: Colgate's passivity bound and the sampled-loop stability bound.

Setting: a device ``1 / (m s^2 + b s)`` (mass, physical damping ``b``) driven through a zero-order hold by a
discrete wall ``H(z) = K + B (1 - z^-1) / T`` sampled every ``T``, optionally ``d`` samples late. Sign
convention: the wall pushes back, ``F(k) = -(K x(k-d) + B (x(k-d) - x(k-d-1)) / T)`` with ``x > 0`` inside.

- Passivity (Colgate & Schenkel 1997): the sampled wall is passive iff ``b > K T / 2 + |B|``, so
  ``K_max = 2 (b - |B|) / T``; b = 1 N s/m, T = 1 ms: 2000 N/m.
- Stability of the loop with the mass: ``K_max ~ 2 (b + B) / T`` (m = 1, b = 1, B = 0: 2000 N/m; B = 1:
  ~4000 N/m) and with ``d`` samples of extra delay ``K_max ~ 2 b / ((1 + 2d) T)`` (~667, 400, 182 N/m for
  d = 1, 2, 5). :func:`sampled_wall_kmax` computes it exactly from the closed-loop eigenvalues.
References: Colgate & Schenkel 1997, J. Robotic Systems 14(1); Gillespie & Cutkosky 1996; Hannaford & Ryu
2002 (the same bound seen from the energy side); Hulin, Preusche & Hirzinger 2006, IROS (physical damping
and delay).
"""

from __future__ import annotations

import numpy as np


def colgate_passive(b_n_s_per_m, k_n_per_m, b_wall_n_s_per_m, dt_s, delay_samples=0) -> np.ndarray:
    """Colgate's condition ``b > K T / 2 + |B|``; with the force ``d`` samples behind the position it acts
    on, ``b > K T (1/2 + d) + |B|`` (the bound of :func:`colgate_kmax`)."""
    return np.asarray(k_n_per_m) < colgate_kmax(b_n_s_per_m, b_wall_n_s_per_m, dt_s, delay_samples)


def colgate_kmax(b_n_s_per_m, b_wall_n_s_per_m, dt_s, delay_samples=0) -> np.ndarray:
    """Largest passive wall stiffness ``2 (b - |B|) / ((1 + 2 d) T)`` (N/m): Colgate's ``2 (b - |B|) / T``
    for a force computed from the current sample, shrunk by ``d`` samples of latency between the position
    and the force (Hulin, Preusche & Hirzinger 2006; :func:`sampled_wall_kmax` gives the exact stability
    limit: with a 1 kg mass, b = 2 N s/m and d = 2 at 1 kHz, 801 N/m against this 800)."""
    d = np.asarray(delay_samples, dtype=float)
    return 2 * (np.asarray(b_n_s_per_m) - np.abs(b_wall_n_s_per_m)) / ((1 + 2 * d) * dt_s)


def handle_damping_n_s_per_m(jacobian_linear, joint_damping_si) -> float:
    """The least viscous damping (N s/m) at a handle moved by joints with damping ``B_i``: the smallest
    eigenvalue of ``(J B^-1 J^T)^-1`` for the handle's linear velocity ``v = J q'`` (``J``: 3 x n, the joints
    that carry the force feedback). This is the ``b`` of Colgate's condition for a wall felt at the handle."""
    j = np.asarray(jacobian_linear, dtype=float)
    b = np.asarray(joint_damping_si, dtype=float)
    mobility = j @ np.diag(1.0 / b) @ j.T
    return float(1.0 / np.linalg.eigvalsh(mobility)[-1])


def _zoh_mass_damper(m: float, b: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH model of ``m x'' + b x' = F``: state ``(x, v)``."""
    if b == 0:
        return np.array([[1.0, dt], [0.0, 1.0]]), np.array([dt * dt / (2 * m), dt / m])
    a = b / m
    e = np.exp(-a * dt)
    phi = np.array([[1.0, (1 - e) / a], [0.0, e]])
    gam = np.array([(dt - (1 - e) / a) / b, (1 - e) / b])
    return phi, gam


def wall_loop_matrix(m: float, b: float, k: float, b_wall: float, dt: float, delay_samples: int = 0):
    """Closed-loop state matrix of device + sampled wall, state ``(x, v, x(k-1), ..., x(k-d-1))``."""
    phi, gam = _zoh_mass_damper(m, b, dt)
    d = int(delay_samples)
    n = 2 + d + 1
    a = np.zeros((n, n))
    a[:2, :2] = phi
    # Force uses x(k-d) and x(k-d-1): index 0 is x(k), index 2 + j is x(k-1-j).
    i_now = 0 if d == 0 else 2 + d - 1
    i_prev = 2 + d
    a[:2, i_now] -= gam * (k + b_wall / dt)
    a[:2, i_prev] += gam * (b_wall / dt)
    # Shift register of past positions.
    a[2, 0] = 1.0
    for j in range(1, d + 1):
        a[2 + j, 2 + j - 1] = 1.0
    return a


def spectral_radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def sampled_wall_kmax(
    m_kg: float, b_n_s_per_m: float, b_wall_n_s_per_m: float, dt_s: float, delay_samples: int = 0
) -> float:
    """Largest wall stiffness for which the sampled loop is asymptotically stable (bisection, N/m)."""

    def stable(k: float) -> bool:
        return (
            spectral_radius(wall_loop_matrix(m_kg, b_n_s_per_m, k, b_wall_n_s_per_m, dt_s, delay_samples))
            < 1.0
        )

    lo, hi = 0.0, 1.0
    while stable(hi):
        lo, hi = hi, hi * 2
        if hi > 1e12:
            return np.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo
