"""The slave's inverse kinematics on floats, one compiled kernel: serial part (3.5)-(3.10), then the gross
stage in closed form (3.11)-(3.37), with every limit check.

:func:`console.kinematics.slave.inverse_kinematics` checks the pose (finite, rigid) and the gripper, calls
:func:`inverse_floats` and turns a refusal into the :class:`~console.kinematics.limits.WorkspaceError` that
names the limit. Built from the float helpers of :mod:`._slave_serial`, :mod:`._slave_parallel` and the
in-range tests of :mod:`.limits`, compiled as they are (:mod:`console._jit`), so the Python source and the
kernel give the same numbers.

References: Cavusoglu 1997, eqs. (3.5)-(3.37).
"""

from __future__ import annotations

import math

from console._jit import kernel
from console.kinematics import _slave_parallel, _slave_serial
from console.kinematics import limits as _limits
from console.kinematics.limits import LIM_INSERTION_MIN

#: Answer codes of :func:`inverse_floats`: solved; insertion too short to give a shaft direction; shaft
#: outside the cone or insertion range; no wrist branch within the limits; an actuated joint out of range.
OK, SHORT, SHAFT, WRIST, ACTUATED = 0, 1, 2, 3, 4

_wrist = kernel(_slave_serial.wrist_floats)
_ball_rotation = kernel(_slave_serial.ball_joint_rotation)
_ball_angles = kernel(_slave_serial.ball_joint_angles)
_parallel = _slave_parallel._inverse_compiled
#: The in-range tests of :mod:`.limits`, compiled (also for :mod:`console.devices.measure_kernel`).
shaft_ok = kernel(_limits.shaft_ok)
actuated_ok = kernel(_limits.actuated_ok)
gripper_ok = kernel(_limits.gripper_ok)


@kernel
def inverse_floats(R, px, py, pz, gripper_offset_m, has_previous, p5, p6, lim, stage_constants):
    """Joints of the tool-tip pose ``(R, p)`` (``R`` row-major, a 9-tuple), the previous wrist ``(p5, p6)``
    when ``has_previous``, the limits as :attr:`~.limits.SlaveLimits.floats`: ``(code, v0, ..., v9)``.

    ``code`` :data:`OK`: ``v`` = theta_s1..theta_s6, t_p3, l1, l2, t_p6. Otherwise the values the refusal
    reports: :data:`SHORT` the insertion; :data:`SHAFT` the shaft direction and insertion; :data:`WRIST` the
    branch's ``(t5, t6)``; :data:`ACTUATED` ``(t_p3, l1, l2, t_p6)``; the other values zero.
    """
    g = gripper_offset_m
    w0, w1, w2 = px - g * R[2], py - g * R[5], pz - g * R[8]
    t4 = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # (3.5)
    if t4 < max(0.5 * lim[LIM_INSERTION_MIN], 1e-9):  # too short to give a shaft direction
        return SHORT, t4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    n0, n1, n2 = w0 / t4, w1 / t4, w2 / t4
    if not shaft_ok(n0, n1, n2, t4, lim):
        return SHAFT, n0, n1, n2, t4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ok, t5, t6 = _wrist(R, w0, w1, w2, has_previous, p5, p6, lim)  # (3.6)-(3.9)
    if not ok:
        return WRIST, t5, t6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    Rb = _ball_rotation(R, t5, t6)  # (3.10)
    t1, t2, t3 = _ball_angles(Rb)
    # (3.11): n_f = R_ball e_z; the roll from R_ball's first column.
    pj = _parallel(Rb[2], Rb[5], Rb[8], t4, (Rb[0], Rb[3], Rb[6]), stage_constants)
    tp3, l1, l2, tp6 = pj[2], pj[5], pj[6], pj[7]
    if not actuated_ok(tp3, l1, l2, tp6, lim):
        return ACTUATED, tp3, l1, l2, tp6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return OK, t1, t2, t3, t4, t5, t6, tp3, l1, l2, tp6
