"""Operator model for headless runs: a hand impedance tracking an intended trajectory, per Cartesian axis.

The hand holding the stylus is a mass-spring-damper whose rest point is the operator's intended
position: ``F_h = K_h (x_int - x) + B_h (v_int - v) + m_h a_int - m_h a``, with ``x`` the handle. The last
term is the hand's inertia, rigidly coupled to the device: it is not a force to compute from a measured
acceleration (that would be an algebraic loop, and unstable when the hand outweighs the handle) but mass
to add to the device's. So :func:`hand_force` returns the other terms and :func:`coupled_step` advances a
device per axis with the hand's mass added (for the joint-space master, pass ``J^T M_h J`` as its
``added_inertia_si``). TELEOPERATION.md writes this as ``F_h = F_h* - Z_h x_m'``.

Defaults are mid-range human values for a stylus held in a precision grip, chosen from the haptics
literature (e.g. Hogan 1989; Kuchenbecker, Park and Niemeyer 2003: hand mass of order 0.1-1 kg, damping a
few N s/m, stiffness of order 100-1000 N/m, rising with grip force).

Intended trajectories (minimum-jerk point-to-point, sinusoid, hold, approach at a speed) are pure
functions of time returning position, velocity and acceleration, vectorized over ``t``.

References: TELEOPERATION.md (common 1-DOF model); T. Flash and N. Hogan, "The coordination of arm
movements", J. Neurosci. 5(7), 1985 (minimum jerk).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from console.plant._integrate import mass_damper_zoh


@dataclass(frozen=True)
class OperatorParams:
    """Hand impedance per Cartesian axis (scalars or ``(3,)``; arrays broadcast over a batch)."""

    mass_kg: float | tuple[float, ...] | np.ndarray = 0.5
    damping_n_s_per_m: float | tuple[float, ...] | np.ndarray = 5.0
    stiffness_n_per_m: float | tuple[float, ...] | np.ndarray = 300.0


class Trajectory(NamedTuple):
    x_m: np.ndarray
    v_m_per_s: np.ndarray
    a_m_per_s2: np.ndarray


class CoupledState(NamedTuple):
    x_m: np.ndarray  # (*batch, n_axes) handle position (hand and device move together)
    v_m_per_s: np.ndarray


class CoupledInputs(NamedTuple):
    intended: Trajectory  # the operator's intended path at this sample
    force_n: np.ndarray  # (*batch, n_axes) every other force on the device (motors, environment)
    device_mass_kg: np.ndarray | float  # apparent mass of the device per axis
    device_damping_n_s_per_m: np.ndarray | float


class CoupledOutput(NamedTuple):
    hand_force_n: np.ndarray  # F_h applied over the sample, without the inertial term


def hand_force(
    params: OperatorParams, intended: Trajectory, x_m: np.ndarray, v_m_per_s: np.ndarray
) -> np.ndarray:
    """``K_h (x_int - x) + B_h (v_int - v) + m_h a_int``; add ``m_h`` to the device's mass (docstring)."""
    return (
        np.asarray(params.stiffness_n_per_m) * (intended.x_m - x_m)
        + np.asarray(params.damping_n_s_per_m) * (intended.v_m_per_s - v_m_per_s)
        + np.asarray(params.mass_kg) * intended.a_m_per_s2
    )


def coupled_step(
    params: OperatorParams, state: CoupledState, inputs: CoupledInputs, dt_s: float
) -> tuple[CoupledState, CoupledOutput]:
    """Hand and device per axis: ``(M_d + m_h) x'' + (B_d + B_h) x' = F + K_h (x_int - x) + ...``.

    The hand's own damping and stiffness act through ``F_h`` evaluated at the start of the sample, except
    the part of ``B_h`` on ``v``, taken into the exact mass-damper step with the device's damping so the
    coupling stays stable for any hand damping.
    """
    f_h = hand_force(params, inputs.intended, state.x_m, state.v_m_per_s)
    b_h = np.asarray(params.damping_n_s_per_m)
    mass = np.asarray(inputs.device_mass_kg) + np.asarray(params.mass_kg)
    damping = np.asarray(inputs.device_damping_n_s_per_m) + b_h
    force = np.asarray(inputs.force_n) + f_h + b_h * state.v_m_per_s
    x, v = mass_damper_zoh(state.x_m, state.v_m_per_s, force, mass, damping, dt_s)
    return CoupledState(x, v), CoupledOutput(f_h)


def _broadcast(t: np.ndarray, *points: np.ndarray) -> tuple[np.ndarray, ...]:
    """``t`` shaped ``(*t, 1)`` against points ``(..., n)``."""
    return (np.asarray(t, dtype=float)[..., None], *(np.asarray(p, dtype=float) for p in points))


def minimum_jerk(
    t_s: np.ndarray, x0_m: np.ndarray, x1_m: np.ndarray, duration_s: float, t0_s: float = 0.0
) -> Trajectory:
    """Flash-Hogan point-to-point: ``x0 + (x1 - x0)(10 s^3 - 15 s^4 + 6 s^5)``, ``s = (t - t0)/T`` clipped."""
    if duration_s <= 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    t, x0, x1 = _broadcast(t_s, x0_m, x1_m)
    s = np.clip((t - t0_s) / duration_s, 0.0, 1.0)
    moving = (t > t0_s) & (t < t0_s + duration_s)
    d = x1 - x0
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = np.where(moving, (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s, 0.0)
    acc = np.where(moving, (60 * s - 180 * s**2 + 120 * s**3) / duration_s**2, 0.0)
    return Trajectory(x0 + d * pos, d * vel, d * acc)


def sinusoid(
    t_s: np.ndarray,
    center_m: np.ndarray,
    amplitude_m: np.ndarray,
    frequency_hz: float,
    phase_rad: float = 0.0,
) -> Trajectory:
    """``center + amplitude sin(2 pi f t + phase)`` per axis."""
    t, c, a = _broadcast(t_s, center_m, amplitude_m)
    w = 2 * np.pi * frequency_hz
    arg = w * t + phase_rad
    return Trajectory(c + a * np.sin(arg), a * w * np.cos(arg), -a * w**2 * np.sin(arg))


def hold(t_s: np.ndarray, x_m: np.ndarray) -> Trajectory:
    """Stay at ``x_m``."""
    t, x = _broadcast(t_s, x_m)
    pos = x + np.zeros_like(t)
    return Trajectory(pos, np.zeros_like(pos), np.zeros_like(pos))


def approach(
    t_s: np.ndarray,
    x0_m: np.ndarray,
    direction: np.ndarray,
    speed_m_per_s: float,
    t0_s: float = 0.0,
    travel_m: float = np.inf,
) -> Trajectory:
    """Hold ``x0`` until ``t0``, then move along the unit ``direction`` at ``speed`` for ``travel_m``.

    The approach-and-contact task: with the surface closer than ``travel_m`` the intended point goes
    on into the tissue, so the hand pushes with its stiffness times the overshoot.
    """
    t, x0, n = _broadcast(t_s, x0_m, direction)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    dist = np.clip(speed_m_per_s * (t - t0_s), 0.0, travel_m)
    moving = (t > t0_s) & (speed_m_per_s * (t - t0_s) < travel_m)
    pos = x0 + dist * n
    vel = np.where(moving, speed_m_per_s, 0.0) * n
    return Trajectory(pos, vel, np.zeros_like(pos))
