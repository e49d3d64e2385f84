"""One tick of the slave below its actuator targets, as one compiled kernel: servos, hydraulic lines, and
the measured tool pose.

The three steps :class:`console.devices.slave_arm.SlaveArm` takes every tick, each the compiled form of the
float code that defines it, so the kernel gives the numbers that code gives in Python:

1. the four PID + lead-screw axes (:func:`console.devices.servo_kernel.step`);
2. the hydraulic wrist and gripper lines: the command enters the delay line, the sample that left it
   goes through the tube-bladder lag, rate limit and stops (:func:`console.plant.hydraulics.lag_axis`);
3. the gross stage's forward Newton solve from last tick's solution
   (:func:`console.kinematics._slave_stage.newton`), the shaft turned by the tool roll
   (:func:`~console.kinematics._slave_stage.turned_ball`), and the tool-tip pose from the ball-joint
   rotation and the wrist (:func:`console.kinematics._slave_serial.tool_pose`).

Step 3 also applies the acceptance and the limit checks of
:func:`console.kinematics.slave.parallel_forward_kinematics_from` (the in-range tests of
:mod:`console.kinematics.limits`). ``info[OK]`` is 1.0 when the pose passed all of them, 0.0 otherwise:
then the caller runs that function itself, which raises the error that names the limit.

References: Cavusoglu 1997, sections 3.1.2 and 4.2.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from console._jit import kernel
from console.devices import servo_kernel as sk
from console.kinematics import _slave_inverse, _slave_stage
from console.kinematics._slave_serial import tool_pose
from console.plant import hydraulics

#: Slots of the ``info`` array: wrist and gripper positions after the lines (3), the wrist rates (2),
#: the delay line's new head, the OK flag, the stage iterate ``(t_p1, t_p2, t_p4, t_p5)``, Newton's
#: convergence flag, the shaft frame ``n_f, d, x_f, y_f`` (10) and the turned ball rotation (9).
WRIST, RATE, HEAD, OK, STAGE, EXACT, FRAME, BALL_R, INFO_SIZE = 0, 3, 5, 6, 7, 11, 12, 22, 31


class TickConstants(NamedTuple):
    """What the tick takes that only the arm's parameters change (a named record: numba compiles
    named tuples, and a field added here is added by name, not by shifting positions)."""

    pid: np.ndarray  # servo_kernel.pid_constants
    screw: np.ndarray  # servo_kernel.screw_constants
    dt_s: float
    lag: np.ndarray  # the lines' per-axis (1 - a, rate_limit dt, lo, hi), 3 x 4
    stage: tuple  # the geometry's stage constants
    tol_m: float
    accept_m: float
    max_iter: int
    limits: tuple  # console.kinematics.limits.SlaveLimits.floats
    gripper_offset_m: float


class TickState(NamedTuple):
    """The arm's state the tick reads: the servo kernel's array, the hydraulic delay line (one row of three
    commands per sample, the oldest at ``head``; advanced in place), the lines' output before the sample,
    and the stage's last solution ``(t_p1, t_p2, t_p4, t_p5)`` that seeds the Newton solve."""

    servo: np.ndarray
    line: np.ndarray
    head: int
    wrist: tuple
    seed: tuple


_tool_pose = kernel(tool_pose)
_lag = hydraulics.compiled_lag_axis
_turned_ball = kernel(_slave_stage.turned_ball)
_actuated_ok, _shaft_ok, _gripper_ok = (
    _slave_inverse.actuated_ok,
    _slave_inverse.shaft_ok,
    _slave_inverse.gripper_ok,
)


@kernel
def step(state, c, target, gripper_cmd):
    """``(servo state, T_fulcrum_tool 4x4, info)`` after one sample of the arm in ``state``
    (:class:`TickState`, its delay line advanced in place) with the constants ``c`` (:class:`TickConstants`)
    toward the six actuator ``target`` values and the gripper command."""
    line, head, wrist, lag_c, lim, dt_s = state.line, state.head, state.wrist, c.lag, c.limits, c.dt_s
    seed = state.seed
    servo = sk.step(state.servo, target, c.pid, c.screw, dt_s)
    info = np.zeros(INFO_SIZE)
    # 2. The lines: what leaves the delay line now, through the lag.
    n = line.shape[0]
    for k in range(3):
        u = target[4 + k] if k < 2 else gripper_cmd
        if n:
            arrived = line[head, k]
            line[head, k] = u
        else:
            arrived = u
        info[WRIST + k], _ = _lag(lag_c[k, 0], lag_c[k, 1], lag_c[k, 2], lag_c[k, 3], arrived, wrist[k])
    if n:
        head = head + 1 if head + 1 < n else 0
    info[HEAD] = head
    info[RATE] = (info[WRIST] - wrist[0]) / dt_s
    info[RATE + 1] = (info[WRIST + 1] - wrist[1]) / dt_s
    # 3. The measured pose.
    T = np.zeros((4, 4))
    T[3, 3] = 1.0
    t3, l1, l2, t6 = servo[sk.X_LOAD], servo[sk.X_LOAD + 1], servo[sk.X_LOAD + 2], servo[sk.X_LOAD + 3]
    t5, t_roll, opening = info[WRIST], info[WRIST + 1], info[WRIST + 2]
    if not (_actuated_ok(t3, l1, l2, t6, lim) and _gripper_ok(opening, lim) and math.isfinite(t5 + t_roll)):
        return servo, T, info
    worst, b1, b2, b4, b5, exact, n0, n1, n2, d, x0, x1, x2, y0, y1, y2 = _slave_stage._newton_compiled(
        t3, l1, l2, seed[0], seed[1], seed[2], seed[3], c.stage, c.tol_m, c.accept_m, c.max_iter
    )
    if not worst <= c.accept_m:
        return servo, T, info
    if not _shaft_ok(n0, n1, n2, d, lim):
        return servo, T, info
    # The shaft turned by the roll, then the tool tip.
    Rb = _turned_ball(t6, n0, n1, n2, x0, x1, x2, y0, y1, y2)
    R, p = _tool_pose(Rb, d, t5, t_roll, c.gripper_offset_m)
    for i in range(3):
        T[i, 0], T[i, 1], T[i, 2], T[i, 3] = R[3 * i], R[3 * i + 1], R[3 * i + 2], p[i]
    info[STAGE], info[STAGE + 1], info[STAGE + 2], info[STAGE + 3] = b1, b2, b4, b5
    info[EXACT] = 1.0 if exact else 0.0
    frame = (n0, n1, n2, d, x0, x1, x2, y0, y1, y2)
    for i in range(10):
        info[FRAME + i] = frame[i]
    for i in range(9):
        info[BALL_R + i] = Rb[i]
    info[OK] = 1.0
    return servo, T, info
