"""Two-port (hybrid parameter) view of the teleoperator, report section 5.1, vectorized over frequency.

Convention (report eq. 5.6): ``[e_in; i_out] = H [i_in; e_out]`` with ``e_in = F_h`` (operator force),
``i_in = x_m'``, ``e_out = F_e`` (environment force) and ``i_out = -x_s'``: the slave's flow counts into the
port, which is how the report's reversed slave axis (its footnote to eq. 5.1) appears when ``x_s`` and
``x_m`` point the same way as in :mod:`console.teleop.controllers`. The ideal teleoperator (a massless rigid
rod) is then ``H = [[0, 1], [-1, 0]]`` (eq. 5.8). Impedances are ``Z(s) = F / x'``: ``F_h = F_h* - Z_op x_m'``
and ``F_e = Z_env x_s'``.

With these, the loop closes as ``F_h* = (h11 + Z_op) x_m' (1 - G)`` with the loop gain of eq. 5.9,
``G = e^{-sT} h12 h21 Z_env / ((h11 + Z_op)(1 + h22 Z_env))``; the return ratio of the feedback loop is
``L = -G`` and the loop is stable when the Nyquist plot of ``L`` does not encircle -1 (for stable factors).
The controllers' h-parameters already contain the channel delays; pass ``delay_s=0`` to :func:`loop_gain`
for them and use ``delay_s`` only with delay-free h-parameters as in the report.
References: Cavusoglu 1997 eqs. 5.6-5.12; Hannaford 1989, IEEE T-RA 5(4); Llewellyn 1952; Anderson & Spong
1989 (direct channel not passive); Niemeyer & Slotine 1991 (wave channel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from console.teleop.controllers import get_controller, validate_gains


@dataclass(frozen=True)
class Devices:
    """Linear device models ``Z = M s + B`` used in the controllers' two-port models."""

    m_master_kg: float = 0.5
    b_master_n_s_per_m: float = 2.0
    m_slave_kg: float = 1.0
    b_slave_n_s_per_m: float = 5.0


def laplace(omega_rad_s) -> np.ndarray:
    """``s = j omega``."""
    return 1j * np.asarray(omega_rad_s, dtype=float)


def impedance(omega_rad_s, m_kg=0.0, b_n_s_per_m=0.0, k_n_per_m=0.0) -> np.ndarray:
    """Mass-damper-spring impedance ``m s + b + k/s`` at ``s = j omega``."""
    s = laplace(omega_rad_s)
    return m_kg * s + b_n_s_per_m + k_n_per_m / s


def _stack(h11, h12, h21, h22) -> np.ndarray:
    h11, h12, h21, h22 = np.broadcast_arrays(*(np.asarray(h, dtype=complex) for h in (h11, h12, h21, h22)))
    return np.stack([np.stack([h11, h12], -1), np.stack([h21, h22], -1)], -2)


def direct_channel_h(omega_rad_s, delay_s: float) -> np.ndarray:
    """Force and velocity sent straight through a delay T each way: ``H = [[0, e^{-sT}], [-e^{-sT}, 0]]``."""
    d = np.exp(-laplace(omega_rad_s) * delay_s)
    return _stack(0 * d, d, -d, 0 * d)


def wave_channel_h(omega_rad_s, b_n_s_per_m: float, delay_s: float) -> np.ndarray:
    """Wave channel, one-way delay T: ``h11 = b tanh(sT)``, ``h12 = -h21 = sech(sT)``, ``h22 = tanh(sT)/b``.

    Niemeyer & Slotine 1991; the report's figure 5.7."""
    st = laplace(omega_rad_s) * delay_s
    return _stack(b_n_s_per_m * np.tanh(st), 1 / np.cosh(st), -1 / np.cosh(st), np.tanh(st) / b_n_s_per_m)


def h_params(
    controller: str,
    gains: dict | None,
    omega_rad_s,
    *,
    delay_fwd_s: float = 0.0,
    delay_bwd_s: float = 0.0,
    devices: Devices | None = None,
) -> np.ndarray:
    """h-parameters ``(..., 2, 2)`` of the linear 1-DOF teleoperator (devices + controller + delays)."""
    ctrl = get_controller(controller)
    if ctrl.linear_model is None:
        raise ValueError(f"{controller} has no linear two-port model (the passivity layer is nonlinear)")
    g = validate_gains(ctrl.name, gains)
    dev = devices or Devices()
    s = laplace(omega_rad_s)
    zm = dev.m_master_kg * s + dev.b_master_n_s_per_m
    zs = dev.m_slave_kg * s + dev.b_slave_n_s_per_m
    return _stack(*ctrl.linear_model(g, s, zm, zs, np.exp(-s * delay_fwd_s), np.exp(-s * delay_bwd_s)))


def loop_gain(h: np.ndarray, z_op, z_env, omega_rad_s=None, delay_s: float = 0.0) -> np.ndarray:
    """Eq. 5.9: ``G = e^{-sT} h12 h21 Z_env / ((h11 + Z_op)(1 + h22 Z_env))``."""
    h11, h12, h21, h22 = h[..., 0, 0], h[..., 0, 1], h[..., 1, 0], h[..., 1, 1]
    g = h12 * h21 * z_env / ((h11 + z_op) * (1 + h22 * z_env))
    if delay_s:
        g = g * np.exp(-laplace(omega_rad_s) * delay_s)
    return g


def llewellyn(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Re h11, Re h22, eta)`` with ``eta = (2 Re h11 Re h22 - Re(h12 h21)) / |h12 h21|``."""
    h11, h12, h21, h22 = h[..., 0, 0], h[..., 0, 1], h[..., 1, 0], h[..., 1, 1]
    p = h12 * h21
    return h11.real, h22.real, (2 * h11.real * h22.real - p.real) / np.abs(p)


def absolutely_stable(h: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Llewellyn: passive terminations cannot destabilize it iff Re h11 >= 0, Re h22 >= 0 and eta >= 1."""
    r11, r22, eta = llewellyn(h)
    return (r11 >= -tol) & (r22 >= -tol) & (eta >= 1 - tol)


def transmitted_impedance(h: np.ndarray, z_env) -> np.ndarray:
    """Impedance the operator feels: ``Z_t = h11 - h12 h21 Z_e / (1 + h22 Z_e)``."""
    h11, h12, h21, h22 = h[..., 0, 0], h[..., 0, 1], h[..., 1, 0], h[..., 1, 1]
    return h11 - h12 * h21 * z_env / (1 + h22 * z_env)


def transparency_error(h: np.ndarray, z_env) -> np.ndarray:
    """``|Z_t - Z_e| / |Z_e|``: zero for a transparent teleoperator."""
    return np.abs(transmitted_impedance(h, z_env) - z_env) / np.abs(z_env)


def delay_margin_s(l0: np.ndarray, omega_rad_s) -> float:
    """Largest extra loop delay that keeps ``L = L0 e^{-j omega T}`` from encircling -1.

    ``l0`` is the delay-free return ratio on a frequency grid (``-G`` of eq. 5.9 without the delay) whose
    closed loop is stable. At each gain crossover ``|L0| = 1`` the delay may eat the phase margin
    ``pm = pi + arg L0`` (mod 2 pi): ``T = pm / omega``; the smallest over crossovers is the margin. Returns
    inf when ``|L0| < 1`` everywhere (no delay destabilizes it) and 0 when already at the limit.
    """
    omega = np.asarray(omega_rad_s, dtype=float)
    mag = np.abs(l0)
    above = mag >= 1.0
    idx = np.flatnonzero(above[1:] != above[:-1])
    if idx.size == 0:
        return np.inf if not above[0] else 0.0
    margins = []
    for i in idx:
        # Interpolate the crossover in log |L0|, then the phase at it.
        f = np.log(mag[i]) / (np.log(mag[i]) - np.log(mag[i + 1]))
        w = omega[i] + f * (omega[i + 1] - omega[i])
        ph = np.angle(l0[i]) + f * np.angle(l0[i + 1] / l0[i])
        margins.append(np.mod(np.pi + ph, 2 * np.pi) / w)
    return float(min(margins))


def encirclements(l: np.ndarray) -> np.ndarray:
    """Net clockwise encirclements of -1 by ``L(j omega)`` over the whole axis, from a positive-frequency
    grid (last axis) that starts near 0 and ends where ``|L|`` is small (conjugate symmetry doubles it)."""
    phase = np.unwrap(np.angle(1.0 + l), axis=-1)
    return np.rint(-2.0 * (phase[..., -1] - phase[..., 0]) / (2 * np.pi)).astype(int)


def max_stable_delay_s(
    controller: str,
    gains: dict | None,
    z_op,
    z_env,
    omega_rad_s,
    delays_s,
    *,
    fwd_fraction: float = 0.5,
    devices: Devices | None = None,
) -> float:
    """Largest round-trip delay on the grid ``delays_s`` (ascending, from 0) up to which the loop with
    operator ``z_op`` and environment ``z_env`` (arrays over ``omega_rad_s``) stays Nyquist-stable.

    The round trip splits ``fwd_fraction`` forward, the rest backward. The frequency grid must resolve the
    delay's phase where ``|L|`` is near 1 (``d omega < pi / (4 T)``). Returns the last stable grid delay,
    ``inf`` if every delay on the grid is stable, and ``nan`` if the loop is unstable at the first one.
    """
    last = np.nan
    for t in np.asarray(delays_s, dtype=float):
        h = h_params(
            controller,
            gains,
            omega_rad_s,
            delay_fwd_s=t * fwd_fraction,
            delay_bwd_s=t * (1 - fwd_fraction),
            devices=devices,
        )
        if encirclements(-loop_gain(h, z_op, z_env)) != 0:
            return last
        last = float(t)
    return np.inf
