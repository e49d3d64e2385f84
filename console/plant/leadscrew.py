"""Gross-stage axes: the lead screws t_p3, l1, l2 and the tool roll, each a DC servo with backlash.

The gross stage (report chapter 2) is a parallel mechanism whose three linear joints are lead screws
driven by DC servo motors; a fourth DC motor rolls the tool arm. Section 4.1 warns about the backlash in the
linear actuators, which the controller meets with a dead-band (section 4.2, :mod:`console.plant.pid`).

Each axis is two bodies in the axis' own coordinate (m for a lead screw, rad for the roll):

* the motor side, the rotor reflected through the transmission ratio ``r`` (load units per motor rad,
  ``lead / 2 pi`` for a screw): mass ``J_m / r^2``, damping ``b_m / r^2``, force ``tau / r`` with the motor
  torque clipped to ``+-motor_torque_limit_nm``;
* the load side (nut, carriage, its share of the platform): mass, viscous damping, Coulomb friction and an
  external force.

Backlash is the dead-zone model: the bodies move independently while ``|x_motor - x_load| < w/2`` and push
each other (unilaterally) at the gap's ends, so a reversal costs exactly ``w`` of motor travel before the
load moves. Contact is resolved per sample at the velocity level (a time-stepping scheme in the style of
Moreau and Stewart): each body's free velocity first (the load's with its friction); where that would
carry the gap past an end, the pair moves as one body (inelastic, with the load's friction) and the gap
closes exactly at the end. No stiff contact spring, so it is stable at the loop's 1 ms. The stroke limits
are rigid stops for the load; the motor side then stops ``w/2`` beyond.

Defaults are chosen (the report gives none): a 2 mm lead, a small DC servo (rotor 1e-5 kg m^2, 0.1 N m)
and 0.1 mm backlash on the screws; the roll through a 1:20 gear with 0.5 deg backlash.

References: Cavusoglu (1997) chapter 2 and section 4.1; M. Nordin and P.-O. Gutman, "Controlling
mechanical systems with backlash - a survey", Automatica 38 (2002): the dead-zone model.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from console.plant._memo import last_by_identity

#: Axis order of every per-axis array in this module.
AXES = ("t_p3", "l1", "l2", "roll")

_LEAD_M_PER_REV = 2e-3
_SCREW = _LEAD_M_PER_REV / (2 * math.pi)  # m per motor rad
_ROLL = 1.0 / 20.0  # rad per motor rad


@dataclass(frozen=True)
class LeadScrewParams:
    """Per-axis parameters (``AXES``); ``_si`` fields are m-based for screws and rad-based for the roll.

    Every field broadcasts against ``(*batch, n_axes)``, so a sweep passes arrays.
    """

    #: Load travel per motor radian (m/rad for a screw: lead / 2 pi; rad/rad for the geared roll).
    ratio_si_per_motor_rad: tuple[float, ...] = (_SCREW, _SCREW, _SCREW, _ROLL)
    motor_inertia_kg_m2: tuple[float, ...] = (1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5)
    motor_damping_nm_s_per_rad: tuple[float, ...] = (1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5)
    motor_torque_limit_nm: tuple[float, ...] = (0.1, 0.1, 0.1, 0.1)
    #: Load mass (kg) or inertia (kg m^2 for the roll).
    load_mass_si: tuple[float, ...] = (0.5, 0.5, 0.5, 2.0e-4)
    load_damping_si: tuple[float, ...] = (2.0, 2.0, 2.0, 1.0e-4)
    #: Coulomb friction on the load side (N, or N m for the roll).
    load_friction_si: tuple[float, ...] = (2.0, 2.0, 2.0, 2.0e-3)
    #: Backlash width (total lost motion) seen at the load: 0.1 mm on the screws, 0.5 deg on the roll.
    backlash_si: tuple[float, ...] = (1.0e-4, 1.0e-4, 1.0e-4, math.radians(0.5))
    stroke_min_si: tuple[float, ...] = (0.10, 0.10, 0.10, -math.pi)
    stroke_max_si: tuple[float, ...] = (0.40, 0.40, 0.40, math.pi)


class LeadScrewState(NamedTuple):
    x_motor_si: np.ndarray  # (*batch, n) motor position reflected to the axis (r * theta)
    v_motor_si: np.ndarray
    x_load_si: np.ndarray  # (*batch, n) load (carriage / tool) position
    v_load_si: np.ndarray


class LeadScrewInputs(NamedTuple):
    motor_torque_cmd_nm: np.ndarray  # (*batch, n) commanded motor torque
    load_force_si: np.ndarray  # (*batch, n) external force on the load (N, or N m for the roll)


class LeadScrewOutput(NamedTuple):
    motor_torque_nm: np.ndarray  # (*batch, n) applied (saturated) torque
    saturated: np.ndarray  # (*batch, n) bool
    engaged: np.ndarray  # (*batch, n) bool: motor and load in contact at a gap end this sample
    gap_si: np.ndarray  # (*batch, n) x_motor - x_load, within [-w/2, w/2]
    at_stop: np.ndarray  # (*batch, n) bool: the load is held at a stroke limit


def reflected(params: LeadScrewParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motor inertia, damping and force limit reflected to the axis: ``J/r^2, b/r^2, tau_max/r``."""
    r = np.asarray(params.ratio_si_per_motor_rad, dtype=float)
    return (
        np.asarray(params.motor_inertia_kg_m2) / r**2,
        np.asarray(params.motor_damping_nm_s_per_rad) / r**2,
        np.asarray(params.motor_torque_limit_nm) / r,
    )


def init(
    params: LeadScrewParams, x_si: np.ndarray | None = None, batch_shape: tuple[int, ...] = ()
) -> LeadScrewState:
    """At rest with motor and load at ``x_si`` (default: mid-stroke), gap centred."""
    lo, hi = np.asarray(params.stroke_min_si, dtype=float), np.asarray(params.stroke_max_si, dtype=float)
    x = 0.5 * (lo + hi) if x_si is None else np.asarray(x_si, dtype=float)
    x = np.broadcast_to(x, np.broadcast_shapes(x.shape, (*batch_shape, len(AXES)))).copy()
    return LeadScrewState(x.copy(), np.zeros_like(x), x, np.zeros_like(x))


class _Arrays(NamedTuple):
    """Parameters as arrays, and the reflected motor (computed once per parameter set)."""

    ratio: np.ndarray
    m_motor: np.ndarray
    b_motor: np.ndarray
    tau_limit: np.ndarray
    m_load: np.ndarray
    b_load: np.ndarray
    friction: np.ndarray
    half_gap: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def _compute_arrays(params: LeadScrewParams) -> _Arrays:
    m_m, b_m, _ = reflected(params)
    return _Arrays(
        np.asarray(params.ratio_si_per_motor_rad, dtype=float),
        m_m,
        b_m,
        np.asarray(params.motor_torque_limit_nm, dtype=float),
        np.asarray(params.load_mass_si, dtype=float),
        np.asarray(params.load_damping_si, dtype=float),
        np.asarray(params.load_friction_si, dtype=float),
        0.5 * np.asarray(params.backlash_si, dtype=float),
        np.asarray(params.stroke_min_si, dtype=float),
        np.asarray(params.stroke_max_si, dtype=float),
    )


_cached_arrays = functools.lru_cache(maxsize=16)(_compute_arrays)


def _arrays(params: LeadScrewParams) -> _Arrays:
    try:
        return _cached_arrays(params)
    except TypeError:  # array-valued fields (a sweep) are unhashable
        return _compute_arrays(params)


def _viscous_velocity(v: np.ndarray, force: np.ndarray, mass: np.ndarray, damping: np.ndarray, dt_s: float):
    """Velocity after a sample of ``m v' + b v = f`` (exact for constant f; b = 0 allowed)."""
    if np.all(damping > 0):
        steady = force / damping
        return steady + (v - steady) * np.exp(-damping / mass * dt_s)
    decay = np.exp(-damping / mass * dt_s)
    steady = np.where(damping > 0, force / np.where(damping > 0, damping, 1.0), 0.0)
    return np.where(damping > 0, steady + (v - steady) * decay, v + force / mass * dt_s)


def _coulomb(v: np.ndarray, impulse_max: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Apply at most ``impulse_max`` of friction against ``v``; sticks when that is enough to stop it."""
    dv = impulse_max / mass
    return np.where(np.abs(v) <= dv, 0.0, v - np.sign(v) * dv)


def step(
    params: LeadScrewParams, state: LeadScrewState, inputs: LeadScrewInputs, dt_s: float
) -> tuple[LeadScrewState, LeadScrewOutput]:
    """Advance every axis by one sample (see module docstring for the contact scheme)."""
    fast = _step_floats(params, state, inputs, dt_s)
    if fast is not None:
        return fast
    a = _arrays(params)
    m_m, m_l, half = a.m_motor, a.m_load, a.half_gap
    tau_cmd = np.asarray(inputs.motor_torque_cmd_nm, dtype=float)
    tau = np.clip(tau_cmd, -a.tau_limit, a.tau_limit)
    x_m, v_m, x_l, v_l = state

    # 1. Free motion of each body: viscous forces, and the load's own Coulomb friction.
    friction_impulse = a.friction * dt_s
    vm = _viscous_velocity(v_m, tau / a.ratio, m_m, a.b_motor, dt_s)
    vl_no_friction = _viscous_velocity(
        v_l, np.asarray(inputs.load_force_si, dtype=float), m_l, a.b_load, dt_s
    )
    vl = _coulomb(vl_no_friction, friction_impulse, m_l)

    # 2. Contact where free motion would carry the gap past an end of [-w/2, w/2] (push only, inelastic):
    # the pair moves as one body with the load's friction and closes the gap exactly at that end.
    gap = x_m - x_l
    predicted = gap + dt_s * (vm - vl)
    over, under = predicted > half, predicted < -half
    engaged = over | under
    m_pair = m_m + m_l
    v_pair = _coulomb((m_m * vm + m_l * vl_no_friction) / m_pair, friction_impulse, m_pair)
    v_rel = (np.where(over, half, -half) - gap) / dt_s
    vm = np.where(engaged, v_pair + m_l / m_pair * v_rel, vm)
    vl = np.where(engaged, v_pair - m_m / m_pair * v_rel, vl)

    # 3. Positions, with the stroke and the gap enforced exactly.
    x_m_new = x_m + dt_s * vm
    x_l_new = x_l + dt_s * vl
    lo, hi = a.lo, a.hi
    at_stop = (x_l_new <= lo) | (x_l_new >= hi)
    vl = np.where((x_l_new <= lo) & (vl < 0) | (x_l_new >= hi) & (vl > 0), 0.0, vl)
    x_l_new = np.clip(x_l_new, lo, hi)
    gap_new = x_m_new - x_l_new
    clamped_gap = np.clip(gap_new, -half, half)
    hit = gap_new != clamped_gap
    # A motor pushing the load into its stop is blocked w/2 beyond it.
    blocked = hit & at_stop
    vm = np.where(blocked, vl, vm)
    # Elsewhere the gap only drifts by round-off: split the correction by mass (keeps the centre of mass).
    correction = np.where(hit & ~at_stop, gap_new - clamped_gap, 0.0)
    x_m_new = np.where(blocked, x_l_new + clamped_gap, x_m_new - correction * m_l / m_pair)
    x_l_new = x_l_new + correction * m_m / m_pair
    out = LeadScrewOutput(tau, tau != tau_cmd, engaged, x_m_new - x_l_new, at_stop)
    return LeadScrewState(x_m_new, vm, x_l_new, vl), out


# Fast path for the loop: one unbatched set of axes with hashable (tuple) parameters, in floats. On arrays
# of four elements each numpy call costs more than the arithmetic, and this step runs every tick.
# tests/plant check it against the array path above.


class _Axis(NamedTuple):
    """One axis' parameters for a given ``dt_s``, with the constant sub-expressions of :func:`step`."""

    ratio: float
    tau_limit: float
    m_motor: float
    m_load: float
    m_pair: float
    viscous: tuple  # (damping, mass, decay) of the motor and the load
    dv_load: float  # friction impulse / load mass
    dv_pair: float  # friction impulse / pair mass
    half: float
    lo: float
    hi: float


@functools.lru_cache(maxsize=16)
def _axes(params: LeadScrewParams, dt_s: float) -> tuple[_Axis, ...]:
    """Per-axis constants; empty when the parameters do not broadcast to one ``(n,)`` set of axes."""
    a = _Arrays(*np.broadcast_arrays(*_compute_arrays(params)))
    if a.ratio.ndim != 1:
        return ()
    # The decays as the array path computes them (np.exp on the same arrays), so both agree to the bit.
    decay_m, decay_l = np.exp(-a.b_motor / a.m_motor * dt_s), np.exp(-a.b_load / a.m_load * dt_s)
    out = []
    for i in range(len(a.ratio)):
        m_m, m_l, b_m, b_l = float(a.m_motor[i]), float(a.m_load[i]), float(a.b_motor[i]), float(a.b_load[i])
        impulse = float(a.friction[i]) * dt_s
        visc = ((b_m, m_m, float(decay_m[i])), (b_l, m_l, float(decay_l[i])))
        out.append(
            _Axis(float(a.ratio[i]), float(a.tau_limit[i]), m_m, m_l, m_m + m_l, visc, impulse / m_l,
                  impulse / (m_m + m_l), float(a.half_gap[i]), float(a.lo[i]), float(a.hi[i]))
        )  # fmt: skip
    return tuple(out)


def _step_floats(params, state, inputs, dt_s):
    """:func:`step` for one ``(n,)`` set of axes and hashable parameters; None when that does not apply."""
    cols = [np.asarray(c) for c in (*state, *inputs)]
    n = cols[0].shape[0] if cols[0].ndim == 1 else 0
    if n == 0 or any(c.shape != (n,) for c in cols):
        return None
    out = step_lists(params, *(c.tolist() for c in cols), dt_s)
    if out is None:
        return None
    x_m, v_m, x_l, v_l, tau, saturated, engaged, gap, at_stop = (np.array(c) for c in out)
    return LeadScrewState(x_m, v_m, x_l, v_l), LeadScrewOutput(tau, saturated, engaged, gap, at_stop)


#: :func:`_axes` for the loop: its last answer by the parameters' identity, () for array-valued ones.
axes_of = last_by_identity(_axes)


def step_lists(params: LeadScrewParams, x_motor, v_motor, x_load, v_load, torque_cmd, load_force, dt_s):
    """:func:`step` on sequences of floats, one entry per axis, for a caller that keeps its state in floats.

    Returns ``(x_motor, v_motor, x_load, v_load, torque, saturated, engaged, gap, at_stop)`` as tuples, or
    None when the parameters have no float form (array-valued, or not one ``(n,)`` set of axes).
    """
    axes = axes_of(params, dt_s)
    n = len(axes)
    if n == 0 or not (
        len(x_motor) == len(v_motor) == len(x_load) == len(v_load) == len(torque_cmd) == len(load_force) == n
    ):
        return None
    cols: tuple[list, ...] = ([], [], [], [], [], [], [], [], [])
    for ax, x_m, v_m, x_l, v_l, tau_cmd, f_load in zip(
        axes, x_motor, v_motor, x_load, v_load, torque_cmd, load_force, strict=True
    ):
        ratio, tau_limit, m_m, m_l, m_pair, visc, dv_load, dv_pair, half, lo, hi = ax
        (b_m, _, decay_m), (b_l, _, decay_l) = visc
        out = axis_step(
            ratio, tau_limit, m_m, m_l, m_pair, b_m, decay_m, b_l, decay_l, dv_load, dv_pair, half, lo, hi,
            x_m, v_m, x_l, v_l, float(tau_cmd), float(f_load), dt_s,
        )  # fmt: skip
        for col, value in zip(cols, out, strict=True):
            col.append(value)
    return tuple(tuple(c) for c in cols)


def axis_step(
    ratio, tau_limit, m_m, m_l, m_pair, b_m, decay_m, b_l, decay_l, dv_load, dv_pair, half, lo, hi,
    x_m, v_m, x_l, v_l, tau_cmd, f_load, dt_s,
):  # fmt: skip
    """One axis of :func:`step_lists` (its constants as :func:`_axes` gives them), in floats; also compiled
    as it is into the loop's servo kernel (:mod:`console.devices.servo_kernel`).

    Returns ``(x_motor, v_motor, x_load, v_load, torque, saturated, engaged, gap, at_stop)``.
    """
    # Viscous decay, Coulomb friction and clips written out: the array path's operations, in its order.
    tau = -tau_limit if tau_cmd < -tau_limit else tau_limit if tau_cmd > tau_limit else tau_cmd
    force = tau / ratio
    if b_m > 0:
        steady = force / b_m
        vm = steady + (v_m - steady) * decay_m
    else:
        vm = v_m + force / m_m * dt_s
    if b_l > 0:
        steady = f_load / b_l
        vl_no_friction = steady + (v_l - steady) * decay_l
    else:
        vl_no_friction = v_l + f_load / m_l * dt_s
    if abs(vl_no_friction) <= dv_load:
        vl = 0.0
    else:  # NaN stays NaN, as with np.sign
        vl = vl_no_friction - dv_load if vl_no_friction > 0 else vl_no_friction + dv_load
    gap = x_m - x_l
    predicted = gap + dt_s * (vm - vl)
    over = predicted > half
    engaged = over or predicted < -half
    if engaged:
        v_pair = (m_m * vm + m_l * vl_no_friction) / m_pair
        if abs(v_pair) <= dv_pair:
            v_pair = 0.0
        else:
            v_pair = v_pair - dv_pair if v_pair > 0 else v_pair + dv_pair
        v_rel = ((half if over else -half) - gap) / dt_s
        vm = v_pair + m_l / m_pair * v_rel
        vl = v_pair - m_m / m_pair * v_rel
    x_m_new = x_m + dt_s * vm
    x_l_new = x_l + dt_s * vl
    low, high = x_l_new <= lo, x_l_new >= hi
    at_stop = low or high
    if (low and vl < 0) or (high and vl > 0):
        vl = 0.0
    if x_l_new < lo:
        x_l_new = lo
    elif x_l_new > hi:
        x_l_new = hi
    gap_new = x_m_new - x_l_new
    clamped_gap = -half if gap_new < -half else half if gap_new > half else gap_new
    if gap_new != clamped_gap:
        if at_stop:  # a motor pushing the load into its stop is blocked w/2 beyond it
            vm = vl
            x_m_new = x_l_new + clamped_gap
        else:  # round-off drift: split the correction by mass
            correction = gap_new - clamped_gap
            x_m_new = x_m_new - correction * m_l / m_pair
            x_l_new = x_l_new + correction * m_m / m_pair
    return x_m_new, vm, x_l_new, vl, tau, tau != tau_cmd, engaged, x_m_new - x_l_new, at_stop
