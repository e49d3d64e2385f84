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

import functools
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
    s = laplace(omega_rad_s)
    return _h_of(controller, gains, omega_rad_s, devices)(np.exp(-s * delay_fwd_s), np.exp(-s * delay_bwd_s))


def _h_of(controller: str, gains: dict | None, omega_rad_s, devices: Devices | None):
    """The law's h-parameters over ``omega_rad_s`` as a function of the two delay factors ``(df, db)``."""
    ctrl = get_controller(controller)
    model = ctrl.linear_model
    if model is None:
        raise ValueError(f"{controller} has no linear two-port model (the passivity layer is nonlinear)")
    g = validate_gains(ctrl.name, gains)
    dev = devices or Devices()
    s = laplace(omega_rad_s)
    zm = dev.m_master_kg * s + dev.b_master_n_s_per_m
    zs = dev.m_slave_kg * s + dev.b_slave_n_s_per_m
    one = np.ones_like(s)
    return lambda df, db: _stack(*model(g, s, zm, zs, df * one, db * one))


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
    closed loop is stable: the formula cannot check that (KFF with no operator impedance is unstable at zero
    delay and still gets a number here); :func:`loop_delay_margin_s` checks it. At each gain crossover
    ``|L0| = 1`` the delay may eat the phase margin ``pm = pi + arg L0`` (mod 2 pi): ``T = pm / omega``; the
    smallest over crossovers is the margin. Returns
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


def characteristic(
    controller: str,
    gains: dict | None,
    z_op,
    z_env,
    omega_rad_s,
    *,
    devices: Devices | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` over ``omega_rad_s``: the closed loop's poles are the roots of ``a(s) + b(s) e^{-sT}`` for a
    round-trip delay ``T``.

    The loop's determinant ``D = (h11 + Z_op)(1 + h22 Z_env) - h12 h21 Z_env`` (eq. 5.9 cleared of its
    fractions) depends on the delays only through the round-trip factor ``z = e^{-sT}``, and for every law
    of the family as ``D = (a + b z) / (1 + d z)``: ``a + b z`` is the characteristic function, ``1 + d z``
    the channel's own denominator (wave variables, the four-channel loops; ``d = 0`` for the others).
    The factors are found from ``D`` at ``z = 0, 1, -1`` and checked at ``z = j``. Raises ``ValueError`` for
    a law whose loop is not of that form.
    """
    h_of = _h_of(controller, gains, omega_rad_s, devices)

    def det(z: complex) -> np.ndarray:
        h = h_of(z, 1.0)
        h11, h12, h21, h22 = h[..., 0, 0], h[..., 0, 1], h[..., 1, 0], h[..., 1, 1]
        return (h11 + z_op) * (1 + h22 * z_env) - h12 * h21 * z_env

    a, d_plus, d_minus = det(0.0), det(1.0), det(-1.0)
    spread = d_plus - d_minus
    tiny = np.abs(spread) <= 1e-12 * np.maximum(np.abs(a), 1e-300)
    d = np.where(tiny, 0.0, (2 * a - d_plus - d_minus) / np.where(tiny, 1.0, spread))
    b = np.where(tiny, 0.0, d_plus * (1 + d) - a)
    check = det(1j)
    if np.any(np.abs(check * (1 + 1j * d) - (a + 1j * b)) > 1e-8 * (np.abs(a) + np.abs(b))):
        raise ValueError(f"the closed loop of {controller} is not first order in the round-trip delay")
    return a, b


def rhp_root_count(f: np.ndarray, omega_rad_s, *, far: np.ndarray | None = None) -> int:
    """Number of roots in the open right half-plane of a function known on ``s = j omega`` (argument
    principle).

    ``f`` must have no poles in the open right half-plane (stable devices and controllers); a pole or zero
    at ``s = 0`` and polynomial growth at high frequency are allowed: their orders are read from the slopes
    of ``log |f|`` at the ends of the grid and taken out exactly (the indented contour). The grid must start
    below and end above the loop's dynamics and resolve its phase; a count that does not come out near an
    integer raises ``ValueError`` saying so. ``far`` is what ``f`` tends to on the big arc when that differs
    from ``f`` on the axis: for ``a + b e^{-sT}`` it is ``a`` (the delay term dies out inside the half-plane),
    which must dominate at the grid's end (``|b / a| < 1``, a retarded or strongly stable neutral loop).
    """
    omega = np.asarray(omega_rad_s, dtype=float)
    f = np.asarray(f, dtype=complex)
    tail = f if far is None else np.asarray(far, dtype=complex)
    _check_grid(omega, f)
    log_w = np.log(omega)
    orders = (
        -(np.log(abs(f[1])) - np.log(abs(f[0]))) / (log_w[1] - log_w[0]),  # the pole order at 0
        (np.log(abs(tail[-1])) - np.log(abs(tail[-2]))) / (log_w[-1] - log_w[-2]),  # the growth at infinity
    )
    for end, order in zip(("start", "end"), orders, strict=True):
        if abs(order - round(order)) > 0.1:  # not yet a power of s there: dynamics beyond the grid
            raise ValueError(
                f"the grid's {end} does not reach the function's asymptote (slope {order:.2f}, not an "
                "integer): widen omega_rad_s past the loop's dynamics"
            )
    phase = np.unwrap(np.angle(f))
    end_phase = phase[-1]
    if far is not None:
        end_phase -= _delayed_turn(f, tail)  # the big arc takes f back to far
    # Clockwise around the right half-plane: 2 x the positive half axis (conjugate symmetry) plus the small
    # and the big arc, which an exact pole of order m at 0 and growth s^n turn by (n + m) pi together.
    count = (round(orders[0]) + round(orders[1])) / 2 - (end_phase - phase[0]) / np.pi
    if abs(count - round(count)) > 0.2:
        raise ValueError(
            f"the root count came out {count:.2f}, not an integer: widen omega_rad_s (from lower and to "
            "higher frequency than the loop's dynamics) or make it finer"
        )
    return round(count)


def _check_grid(omega: np.ndarray, f: np.ndarray) -> None:
    if omega.ndim != 1 or omega.size < 4 or omega[0] <= 0 or np.any(np.diff(omega) <= 0):
        raise ValueError("omega_rad_s must be an ascending grid of at least 4 positive frequencies")
    if f.shape != omega.shape:
        raise ValueError(f"f has shape {f.shape}, the grid {omega.shape}")
    if not np.all(np.isfinite(f)) or np.any(f == 0):
        raise ValueError("the characteristic function is zero or not finite on the grid (a root on the axis)")


def _delayed_turn(f: np.ndarray, far: np.ndarray) -> float:
    """The phase of ``f / far`` at the grid's end, which the big arc undoes; checks first that the grid
    follows the delayed term ``f - far`` (it turns by ``omega T``) and that it dies out at the end."""
    delayed = f - far
    felt = np.abs(delayed) > 1e-3 * np.abs(far)
    turn = np.abs(np.angle(delayed[1:] / np.where(delayed[:-1] == 0, 1.0, delayed[:-1])))
    if np.any(turn[felt[1:] & felt[:-1]] > np.pi / 4):
        raise ValueError("the frequency grid is too coarse for the delayed term (it turns over pi/4 a step)")
    rest = f[-1] / far[-1]
    if not abs(rest - 1.0) < 1.0:
        raise ValueError("the delayed term does not die out at the grid's end (|b / a| >= 1): neutral")
    return float(np.angle(rest))


def _neutral(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the delayed term keeps ``|b / a| >= 1`` at the grid's end: a neutral loop with roots in the
    right half-plane, or arbitrarily close to the axis, for every delay above zero (the ideal four-channel
    coupling, whose transparency holds at all frequencies, is one)."""
    return bool(abs(b[-1]) >= abs(a[-1]) * (1 - 1e-9))


def loop_delay_margin_s(
    controller: str,
    gains: dict | None,
    z_op,
    z_env,
    omega_rad_s,
    *,
    devices: Devices | None = None,
) -> float:
    """Round-trip delay at which the closed loop first loses stability, by the exact crossing method.

    Roots of ``a + b e^{-sT}`` (:func:`characteristic`) cross the imaginary axis only at ``|b / a| = 1``, at
    the delays of :func:`delay_margin_s` applied to ``b / a``. This checks what that formula assumes: the
    loop must be stable at zero delay (:func:`rhp_root_count`), else the margin is ``nan``. ``inf`` when no
    delay destabilizes it, 0 for a neutral loop that any delay destabilizes. Unlike ``delay_margin_s(-G)``,
    it holds when the delay also enters ``h11`` (P+d force feedback) and with no operator impedance.
    """
    a, b = characteristic(controller, gains, z_op, z_env, omega_rad_s, devices=devices)
    if rhp_root_count(a + b, omega_rad_s) != 0:
        return np.nan
    if _neutral(a, b):
        return 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(a != 0, b / np.where(a != 0, a, 1.0), np.inf)
    return delay_margin_s(ratio, omega_rad_s)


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
    operator ``z_op`` and environment ``z_env`` (arrays over ``omega_rad_s``) stays stable.

    Each grid delay is tested by counting the closed-loop roots in the right half-plane
    (:func:`rhp_root_count` of :func:`characteristic`), so neither a pole at the origin (no operator
    impedance) nor a delay inside ``h11`` (P+d force feedback) misleads it. Only the round trip enters the
    loop of these laws, so ``fwd_fraction`` does not change the answer (it is kept for existing scripts).
    A neutral loop (``|b / a| >= 1`` at high frequency) is unstable at every delay above zero. The
    frequency grid must resolve the delay's phase (``d omega < pi / (4 T)``). Returns the last stable
    grid delay, ``inf`` if every delay on the grid is stable, and ``nan`` if the loop is unstable at the
    first one.
    """
    if not 0.0 <= fwd_fraction <= 1.0:
        raise ValueError("fwd_fraction must be within [0, 1]")
    omega = np.asarray(omega_rad_s, dtype=float)
    a, b = characteristic(controller, gains, z_op, z_env, omega, devices=devices)
    neutral = _neutral(a, b)
    felt = np.abs(b) > 1e-3 * np.abs(a)  # where the delayed term can turn the phase
    last = np.nan
    for t in np.asarray(delays_s, dtype=float):
        if t > 0 and neutral:
            return last
        if np.any(np.diff(omega)[felt[1:]] * t > np.pi / 4):
            raise ValueError(f"the frequency grid is too coarse for a {t * 1e3:g} ms delay (d omega < pi/4T)")
        if rhp_root_count(a + b * np.exp(-1j * omega * t), omega, far=a if t > 0 else None) != 0:
            return last
        last = float(t)
    return np.inf


def felt_stiffness_n_per_m(controller: str, gains: dict | None, k_env_n_per_m: float) -> float:
    """The stiffness the operator feels on a tissue of ``k_env_n_per_m`` at low frequency: ``K_felt`` of
    ``Z_t(j omega) -> K_felt / (j omega)`` (:func:`transmitted_impedance`, 0.01 rad/s). KFF gives ``kf K``
    in series with the slave's PD, position control (no force feedback) 0. A passivity layer (``+tdpa``) is
    read as its base law. Remembered per argument set (a live snapshot asks every 10 ms)."""
    return _felt(controller.split("+")[0], tuple(sorted((gains or {}).items())), float(k_env_n_per_m))


@functools.lru_cache(maxsize=256)
def _felt(base: str, gains: tuple, k_env_n_per_m: float) -> float:
    g = {k: v for k, v in gains if k in {spec.name for spec in get_controller(base).gains}}
    omega = np.array([0.01])
    z_t = transmitted_impedance(h_params(base, g, omega), impedance(omega, k_n_per_m=k_env_n_per_m))
    return max(float((1j * omega * z_t).real[0]), 0.0)
