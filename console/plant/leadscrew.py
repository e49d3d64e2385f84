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

from console._jit import kernel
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


def step(
    params: LeadScrewParams, state: LeadScrewState, inputs: LeadScrewInputs, dt_s: float
) -> tuple[LeadScrewState, LeadScrewOutput]:
    """Advance every axis by one sample (see module docstring for the contact scheme)."""
    fast = _step_floats(params, state, inputs, dt_s)
    if fast is not None:
        return fast
    # A batch (or array-valued parameters): the same law, element by element, compiled.
    x = [np.asarray(v, dtype=float) for v in (*state, inputs.motor_torque_cmd_nm, inputs.load_force_si)]
    constants = _constant_rows(params, dt_s)
    shape = np.broadcast_shapes(*(v.shape for v in x), *(c.shape for c in constants))
    out = np.empty((9, math.prod(shape)))
    _axes_batch(
        np.stack([np.broadcast_to(c, shape).ravel() for c in constants]),
        np.stack([np.broadcast_to(v, shape).ravel() for v in x]), float(dt_s), out,
    )  # fmt: skip
    x_m, v_m, x_l, v_l, tau, saturated, engaged, gap, at_stop = (row.reshape(shape) for row in out)
    flags = (saturated != 0.0, engaged != 0.0, at_stop != 0.0)
    return LeadScrewState(x_m, v_m, x_l, v_l), LeadScrewOutput(tau, flags[0], flags[1], gap, flags[2])


def _constant_rows(params: LeadScrewParams, dt_s: float) -> list[np.ndarray]:
    """:func:`axis_step`'s first 14 arguments as arrays (:func:`_axes` takes them per axis)."""
    a = _arrays(params)
    decay_m, decay_l = np.exp(-a.b_motor / a.m_motor * dt_s), np.exp(-a.b_load / a.m_load * dt_s)
    impulse = a.friction * dt_s
    m_pair = a.m_motor + a.m_load
    return [a.ratio, a.tau_limit, a.m_motor, a.m_load, m_pair, a.b_motor, decay_m, a.b_load, decay_l,
            impulse / a.m_load, impulse / m_pair, a.half_gap, a.lo, a.hi]  # fmt: skip


# The law is axis_step, in floats. One unbatched set of axes with hashable (tuple) parameters (the loop's
# case) runs it as Python floats (on arrays of four elements each numpy call costs more than the
# arithmetic); a batch runs it compiled, element by element (_axes_batch).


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
    rows = np.broadcast_arrays(*_constant_rows(params, dt_s))
    if rows[0].ndim != 1:
        return ()
    out = []
    for ratio, tau_limit, m_m, m_l, m_pair, b_m, decay_m, b_l, decay_l, dv_load, dv_pair, half, lo, hi in zip(
        *(r.tolist() for r in rows), strict=True
    ):
        visc = ((b_m, m_m, decay_m), (b_l, m_l, decay_l))
        out.append(_Axis(ratio, tau_limit, m_m, m_l, m_pair, visc, dv_load, dv_pair, half, lo, hi))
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
    # Viscous decay, Coulomb friction and clips written out.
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


#: :func:`axis_step` compiled (console._jit): the batch below and the loop's servo kernel call it.
compiled_axis_step = kernel(axis_step)


@kernel
def _axes_batch(constants, x, dt_s, out):
    """:func:`axis_step` for every column: ``constants`` its 14 constant arguments (rows), ``x`` the motor
    and load positions and velocities, the torque command and the load force (6 rows); ``out`` its 9
    results (the flags as 1.0 or 0.0)."""
    c = constants
    for i in range(x.shape[1]):
        x_m, v_m, x_l, v_l, tau, saturated, engaged, gap, at_stop = compiled_axis_step(
            c[0, i], c[1, i], c[2, i], c[3, i], c[4, i], c[5, i], c[6, i], c[7, i], c[8, i], c[9, i],
            c[10, i], c[11, i], c[12, i], c[13, i], x[0, i], x[1, i], x[2, i], x[3, i], x[4, i], x[5, i],
            dt_s,
        )  # fmt: skip
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = x_m, v_m, x_l, v_l, tau
        out[5, i] = 1.0 if saturated else 0.0
        out[6, i] = 1.0 if engaged else 0.0
        out[7, i] = gap
        out[8, i] = 1.0 if at_stop else 0.0
