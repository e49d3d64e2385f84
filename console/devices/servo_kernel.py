"""One tick of the slave's four servoed axes (three lead screws and the tool roll), as one compiled kernel.

Each axis: the PID with anti-windup and dead-band of report section 4.2 on the load-side measurement, then
the lead screw with backlash it drives (:func:`console.plant.pid.axis_step`,
:func:`console.plant.leadscrew.axis_step`, compiled here as they are, so the kernel computes the numbers
their float steps compute). :class:`console.devices.slave_arm.SlaveArm` keeps the state in one float array.

References: Cavusoglu 1997, section 4.2.
"""

from __future__ import annotations

import numpy as np

from console._jit import kernel
from console.plant import leadscrew, pid

N_AXES = 4
#: Slots of the state array (each ``N_AXES`` long): the PID's integral, filtered derivative and last
#: measurement, then the screws' motor position and velocity and load position and velocity.
INTEGRAL, DERIVATIVE, Y_PREV, X_MOTOR, V_MOTOR, X_LOAD, V_LOAD, STATE_SIZE = 0, 4, 8, 12, 16, 20, 24, 28
#: Columns of the PID constants (one row per axis): the fields of :func:`console.plant.pid._per_joint`.
PID_COLUMNS = 9
#: Columns of the screw constants (one row per axis): :func:`console.plant.leadscrew.axis_step`'s first 14.
SCREW_COLUMNS = 14

_pid = pid.compiled_axis_step
_screw = leadscrew.compiled_axis_step


def pid_constants(joints: tuple) -> np.ndarray:
    """``(N_AXES, PID_COLUMNS)`` from :func:`console.plant.pid._per_joint`'s answer."""
    return np.array([[float(v) for v in joint] for joint in joints], dtype=float)


def screw_constants(axes: tuple) -> np.ndarray:
    """``(N_AXES, SCREW_COLUMNS)`` from :func:`console.plant.leadscrew.axes_of`'s answer."""
    rows = []
    for ratio, tau_limit, m_m, m_l, m_pair, visc, dv_load, dv_pair, half, lo, hi in axes:
        (b_m, _, decay_m), (b_l, _, decay_l) = visc
        rows.append(
            [ratio, tau_limit, m_m, m_l, m_pair, b_m, decay_m, b_l, decay_l, dv_load, dv_pair, half, lo, hi]
        )
    return np.array(rows, dtype=float)


@kernel
def step(x, target, pid_c, screw_c, dt_s):
    """The new state array after one sample, servoing axis ``j`` to ``target[j]`` (no load force)."""
    out = np.empty(STATE_SIZE)
    for j in range(N_AXES):
        p = pid_c[j]
        integ, d, y, u, _, _, _ = _pid(
            p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7] != 0.0, p[8],
            x[INTEGRAL + j], x[DERIVATIVE + j], x[Y_PREV + j], target[j], x[X_LOAD + j], 0.0, dt_s,
        )  # fmt: skip
        c = screw_c[j]
        x_m, v_m, x_l, v_l, _, _, _, _, _ = _screw(
            c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13],
            x[X_MOTOR + j], x[V_MOTOR + j], x[X_LOAD + j], x[V_LOAD + j], u, 0.0, dt_s,
        )  # fmt: skip
        out[INTEGRAL + j], out[DERIVATIVE + j], out[Y_PREV + j] = integ, d, y
        out[X_MOTOR + j], out[V_MOTOR + j], out[X_LOAD + j], out[V_LOAD + j] = x_m, v_m, x_l, v_l
    return out
