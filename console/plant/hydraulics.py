"""Hydraulic millirobot actuators: wrist pitch (t_s5), wrist roll (t_s6) and the gripper.

Each joint is driven by a pair of water-filled bladders at the end of a long tube (report chapter 2). The
report (section 4.1) names the two effects that limit the millirobot: the *transmission delay* of the
pressure wave along the tubing and the *first-order lag* of the tube-bladder RC. The model is, per axis,

    command --> [delay of N samples] --> [first-order lag, time constant tau] --> [joint stops] --> position

Delay. Eq. (4.1) gives the wave-front speed in a liquid-filled elastic tube (Korteweg's formula),

    c = sqrt((K / rho) / (1 + K d / (E t)))

with water's bulk modulus K and density rho and the tube's diameter-to-wall ratio d/t and modulus E. The
report's tubing: a thick Nylon 11 section (d/t = 3.5, E = 0.5e3 psi) and a thin PTFE section (d/t = 2.2,
E = 33-65e3 psi), estimated at 28.6 ms and 1.3-1.6 ms; measured 32-38 ms in all. The report gives no tube
lengths. With K = 2.2 GPa and rho = 1000 kg/m^3 the wave speeds are 31.4 m/s and 314-432 m/s, so:

* thick section 0.90 m  -> 28.7 ms (the report's 28.6 ms is 0.897 m);
* thin section 0.53 m   -> 1.23-1.69 ms. No single length gives both ends of "1.3-1.6 ms" (the wave
  speeds differ by 1.37x, the estimates by 1.23x); 0.53 m keeps both ends within 6 %;
* a lumped 5 ms for what (4.1) neglects, the viscous losses and the bladders' filling ("we are currently
  working on the model ... including the viscous effects"). It brings the total to ~35 ms, the middle of
  the measured 32-38 ms; it is a calibration, not a derived number.

Lag. The tube's flow resistance and the bladders' compliance form an RC: ``tau y' + y = u``. Its corner is
set to table 2.2's measured millirobot bandwidth of ~6 Hz (design goal, table 2.1: 5 Hz min), i.e.
``tau = 1 / (2 pi 6 Hz) = 26.5 ms``. A pure delay does not change the gain, so the -3 dB bandwidth of the
actuator is the RC corner; :func:`bandwidth_hz` computes it from the (sampled) frequency response with the
delay in it all the same, so the check does not rest on that argument.

Ranges (tables 2.1-2.3): wrist flexion 90 deg (+-45 deg about straight), wrist roll 285 deg (+-142.5 deg),
gripper opening 0-8 mm. Speeds of table 2.3 (flexion 360 deg/s, roll 540 deg/s, gripper closes in 0.5 s)
are design goals of the second version and are available as an optional rate limit.

References: Cavusoglu (1997) eq. (4.1), section 4.1, tables 2.1-2.3.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq

from console._jit import kernel
from console.plant._memo import last_by_identity
from console.plant.delay_line import DelayLineState, delay_init, delay_step

#: Pascals per psi (the report gives the tube moduli in psi).
PA_PER_PSI = 6894.757293168361

#: Axis order of every per-axis array in this module.
AXES = ("wrist_pitch", "wrist_roll", "gripper")

#: Table 2.1: wrist flexion range of motion, 90 deg.
WRIST_FLEXION_RANGE_RAD = math.radians(90.0)
#: Table 2.2: measured wrist roll range of motion, 285 deg.
WRIST_ROLL_RANGE_RAD = math.radians(285.0)
#: Table 2.3: grasper opening width, 8 mm.
GRIPPER_OPENING_M = 8e-3
#: Table 2.3 speed goals (second version): flexion 360 deg/s, roll 540 deg/s, gripper full close in 0.5 s.
TABLE_2_3_RATE_LIMIT_SI = (math.radians(360.0), math.radians(540.0), GRIPPER_OPENING_M / 0.5)
#: Table 2.2: measured millirobot bandwidth.
MEASURED_BANDWIDTH_HZ = 6.0
#: PTFE modulus range given in section 4.1.
PTFE_MODULUS_RANGE_PA = (33e3 * PA_PER_PSI, 65e3 * PA_PER_PSI)


@dataclass(frozen=True)
class TubeSection:
    """One section of hydraulic tubing: length, diameter-to-wall ratio d/t and the wall's Young modulus."""

    material: str
    length_m: float
    d_over_t: float
    youngs_modulus_pa: float


#: Thick section: Nylon 11, d/t = 3.5, E = 0.5e3 psi (section 4.1); length chosen (module docstring).
NYLON_11_THICK = TubeSection("Nylon 11", 0.90, 3.5, 0.5e3 * PA_PER_PSI)
#: Thin section: PTFE, d/t = 2.2, E = 49e3 psi (middle of the report's 33-65e3 psi); length chosen.
PTFE_THIN = TubeSection("PTFE", 0.53, 2.2, 49e3 * PA_PER_PSI)


@dataclass(frozen=True)
class HydraulicParams:
    """Parameters of the three hydraulic axes (``AXES``); per-axis tuples are in SI (rad, rad, m)."""

    #: Bulk modulus of water, 2.2 GPa (KINEMATICS.md "Numbers").
    bulk_modulus_pa: float = 2.2e9
    #: Density of water (saline), 1000 kg/m^3.
    density_kg_per_m3: float = 1000.0
    #: Tube sections from the manifold to the bladders, in series.
    sections: tuple[TubeSection, ...] = (NYLON_11_THICK, PTFE_THIN)
    #: Lumped delay for the viscous effects and bladders neglected by (4.1); calibrated to 32-38 ms.
    viscous_bladder_delay_s: float = 5.0e-3
    #: Tube-bladder RC time constant: corner at table 2.2's ~6 Hz.
    lag_time_constant_s: float = 1.0 / (2.0 * math.pi * MEASURED_BANDWIDTH_HZ)
    #: Joint stops (rad, rad, m): tables 2.1-2.3.
    position_min_si: tuple[float, float, float] = (
        -WRIST_FLEXION_RANGE_RAD / 2,
        -WRIST_ROLL_RANGE_RAD / 2,
        0.0,
    )
    position_max_si: tuple[float, float, float] = (
        WRIST_FLEXION_RANGE_RAD / 2,
        WRIST_ROLL_RANGE_RAD / 2,
        GRIPPER_OPENING_M,
    )
    #: Optional speed limit per axis (rad/s, rad/s, m/s); inf = none. See ``TABLE_2_3_RATE_LIMIT_SI``.
    rate_limit_si: tuple[float, float, float] = field(default=(math.inf, math.inf, math.inf))


class HydraulicState(NamedTuple):
    """Commands in flight (delay line of shape ``(*batch, 3, N)``) and the joint positions ``(*batch, 3)``."""

    in_flight: DelayLineState
    position_si: np.ndarray


class HydraulicOutput(NamedTuple):
    position_si: np.ndarray  # (*batch, 3) joint positions after this sample
    at_stop: np.ndarray  # (*batch, 3) bool: the position is held at a joint stop


def wave_speed_m_per_s(
    bulk_modulus_pa: float, density_kg_per_m3: float, d_over_t: float, youngs_modulus_pa: float
) -> np.ndarray:
    """Eq. (4.1): pressure-wave speed in a liquid-filled elastic tube, ``sqrt((K/rho) / (1 + K d/(E t)))``."""
    k = np.asarray(bulk_modulus_pa, dtype=float)
    return np.sqrt((k / density_kg_per_m3) / (1.0 + k * np.asarray(d_over_t) / np.asarray(youngs_modulus_pa)))


def section_delay_s(params: HydraulicParams, section: TubeSection) -> float:
    """Travel time of the pressure wave along one section, ``length / c`` with ``c`` from eq. (4.1)."""
    c = wave_speed_m_per_s(
        params.bulk_modulus_pa, params.density_kg_per_m3, section.d_over_t, section.youngs_modulus_pa
    )
    return float(section.length_m / c)


def transmission_delay_s(params: HydraulicParams) -> float:
    """Total command-to-bladder delay: the wave travel of every section plus the viscous/bladder term."""
    return sum(section_delay_s(params, s) for s in params.sections) + params.viscous_bladder_delay_s


def delay_samples(params: HydraulicParams, dt_s: float) -> int:
    """The transmission delay rounded to a whole number of samples of ``dt_s``."""
    if dt_s <= 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    return round(transmission_delay_s(params) / dt_s)


def lag_pole(params: HydraulicParams, dt_s: float) -> float | np.ndarray:
    """Pole ``a = exp(-dt/tau)`` of the ZOH-discretized tube-bladder lag ``y[k] = a y[k-1] + (1-a) u``.

    ``lag_time_constant_s`` may be an array (a sweep, broadcasting against ``(*batch, 3)``); the delay
    cannot vary within a batch, its ring buffer has one length.
    """
    return np.exp(-dt_s / np.asarray(params.lag_time_constant_s, dtype=float))


def frequency_response(params: HydraulicParams, freq_hz: np.ndarray, dt_s: float | None = None) -> np.ndarray:
    """Complex gain from command to position (no stops), delay included.

    ``dt_s=None``: continuous ``e^{-s T} / (1 + s tau)`` with the exact delay ``T``. Otherwise the sampled
    model that :func:`step` implements, ``(1 - a) z^-N / (1 - a z^-1)`` with ``N = delay_samples``.
    """
    f = np.asarray(freq_hz, dtype=float)
    if dt_s is None:
        s = 2j * np.pi * f
        return np.exp(-s * transmission_delay_s(params)) / (1.0 + s * params.lag_time_constant_s)
    z_inv = np.exp(-2j * np.pi * f * dt_s)
    a = lag_pole(params, dt_s)
    return (1.0 - a) * z_inv ** delay_samples(params, dt_s) / (1.0 - a * z_inv)


def bandwidth_hz(params: HydraulicParams, dt_s: float | None = None) -> float:
    """-3 dB bandwidth: the lowest frequency where ``|H| = 1/sqrt(2)`` (H from :func:`frequency_response`)."""
    f_hi = 0.5 / dt_s if dt_s is not None else 1e3 / params.lag_time_constant_s
    target = 1.0 / math.sqrt(2.0)

    def gap(f: float) -> float:
        return float(abs(frequency_response(params, np.array(f), dt_s))) - target

    if gap(f_hi * 0.999) > 0:
        raise ValueError("the response does not fall 3 dB below the Nyquist frequency")
    return float(brentq(gap, 1e-6, f_hi * 0.999, xtol=1e-9))


def init(
    params: HydraulicParams,
    dt_s: float,
    position_si: np.ndarray | None = None,
    batch_shape: tuple[int, ...] = (),
) -> HydraulicState:
    """At rest at ``position_si`` (default: the middle of the stops) with that command in flight."""
    lo, hi = np.asarray(params.position_min_si), np.asarray(params.position_max_si)
    if position_si is None:
        position_si = 0.5 * (lo + hi)
    position = np.asarray(position_si, dtype=float)
    position = np.broadcast_to(
        position, np.broadcast_shapes(position.shape, (*batch_shape, len(AXES)))
    ).copy()
    return HydraulicState(delay_init(position.shape, delay_samples(params, dt_s), position), position)


def step(
    params: HydraulicParams, state: HydraulicState, command_si: np.ndarray, dt_s: float
) -> tuple[HydraulicState, HydraulicOutput]:
    """Advance one sample: the command enters the tubing, the one sent N samples ago drives the lag.

    ``command_si`` has shape ``(*batch, 3)`` (rad, rad, m). The lag is ``y[k] = a y[k-1] + (1-a) u[k-N]``,
    its change limited by ``rate_limit_si * dt_s`` and its value held at the joint stops.
    """
    command = np.asarray(command_si, dtype=float)
    if command.shape != state.position_si.shape:
        raise ValueError(f"command shape {command.shape} != state shape {state.position_si.shape}")
    in_flight, arrived = delay_step(state.in_flight, command)
    lag = _per_axis(params, dt_s, command.shape)
    if lag:
        # The loop's case, one set of axes: floats, each numpy call on 3 elements costing more than its math.
        held, at_stop = _lag_floats(lag, arrived.tolist(), state.position_si.tolist())
        y_new = np.array(held)
        return HydraulicState(in_flight, y_new), HydraulicOutput(y_new, np.array(at_stop))
    # A batch (or array-valued parameters): the same law, element by element, compiled.
    y = np.asarray(state.position_si, dtype=float)
    cols = _lag_columns(params, dt_s)
    shape = np.broadcast_shapes(y.shape, *(c.shape for c in cols))
    out = np.empty((2, math.prod(shape)))
    _lag_batch(np.stack([np.broadcast_to(c, shape).ravel() for c in cols]),
               np.broadcast_to(arrived, shape).ravel(), np.broadcast_to(y, shape).ravel(), out)  # fmt: skip
    y_new = out[0].reshape(shape)
    return HydraulicState(in_flight, y_new), HydraulicOutput(y_new, out[1].reshape(shape) != 0.0)


def _lag_columns(params: HydraulicParams, dt_s: float) -> list[np.ndarray]:
    """:func:`lag_axis`'s constants ``(1 - a, rate_limit dt, lo, hi)`` as float arrays (per axis, or per
    batch element for array-valued parameters)."""
    limits = (1.0 - lag_pole(params, dt_s), np.asarray(params.rate_limit_si, dtype=float) * dt_s,
              params.position_min_si, params.position_max_si)  # fmt: skip
    return [np.asarray(c, dtype=float) for c in limits]


@functools.lru_cache(maxsize=16)
def _constants(params: HydraulicParams, dt_s: float, shape: tuple[int, ...]) -> tuple[tuple[float, ...], ...]:
    """Per axis ``(1 - a, rate_limit dt, lo, hi)`` as :func:`step` computes them; () unless ``shape`` is one
    ``(n,)`` set of axes the parameters broadcast to."""
    if len(shape) != 1:
        return ()
    try:
        columns = [np.broadcast_to(c, shape).tolist() for c in _lag_columns(params, dt_s)]
    except ValueError:
        return ()
    return tuple(zip(*columns, strict=True))


#: :func:`_constants` for the loop: its last answer by the parameters' identity, () for array-valued ones.
_per_axis = last_by_identity(_constants)


def step_lists(
    params: HydraulicParams, in_flight: list, head: int, position_si, command_si, dt_s: float
) -> tuple[int, tuple[float, ...], tuple[bool, ...]] | None:
    """:func:`step` on floats for one set of axes, for a caller that keeps its state in floats.

    ``in_flight`` is the delay line as a list of the last N commands (sequences of floats, one per axis),
    the oldest at ``head``, the layout of :class:`DelayLineState` along its last axis; it is advanced in
    place, so no buffer is copied. Returns ``(head, position_si, at_stop)``, the new head and tuples, or
    None when the parameters have no float form (array-valued, or not one set of ``len(command_si)`` axes).
    """
    n_axes = len(command_si)
    lag = _per_axis(params, dt_s, (n_axes,))
    if not lag or len(position_si) != n_axes:
        return None
    n = len(in_flight)
    if n:
        arrived = in_flight[head]
        in_flight[head] = command_si
        head = head + 1 if head + 1 < n else 0
    else:
        arrived = command_si
    held, at_stop = _lag_floats(lag, arrived, position_si)
    return head, tuple(held), tuple(at_stop)


def _lag_floats(lag, arrived, position_si) -> tuple[list[float], list[bool]]:
    """The lag, rate limit and stops of :func:`step` per axis (its array operations, in floats)."""
    held, at_stop = [], []
    for (gain, max_dy, lo, hi), u, y in zip(lag, arrived, position_si, strict=True):
        y_new, stopped = lag_axis(gain, max_dy, lo, hi, float(u), y)
        held.append(y_new)
        at_stop.append(stopped)
    return held, at_stop


def lag_axis(gain: float, max_dy: float, lo: float, hi: float, u: float, y: float) -> tuple[float, bool]:
    """One axis of :func:`_lag_floats` (its constants as :func:`_constants` gives them): the new position
    from the arrived command ``u`` and the last position ``y``, and whether a stop holds it; also compiled
    in the slave's tick (:mod:`console.devices.measure_kernel`)."""
    dy = gain * (u - y)
    dy = -max_dy if dy < -max_dy else dy
    y_free = y + (max_dy if dy > max_dy else dy)
    y_new = lo if y_free < lo else y_free
    y_new = hi if y_new > hi else y_new
    return y_new, y_free != y_new


#: :func:`lag_axis` compiled (console._jit): the batch below and the slave's tick call it.
compiled_lag_axis = kernel(lag_axis)


@kernel
def _lag_batch(constants, arrived, y, out):
    """:func:`lag_axis` for every element: ``constants`` its four (rows), the arrived commands and the last
    positions; ``out`` the new positions and the stop flags (1.0 or 0.0)."""
    c = constants
    for i in range(y.size):
        y_new, stopped = compiled_lag_axis(c[0, i], c[1, i], c[2, i], c[3, i], arrived[i], y[i])
        out[0, i], out[1, i] = y_new, 1.0 if stopped else 0.0
