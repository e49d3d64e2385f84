"""The slave's tick from its Cartesian command, as one compiled kernel: inverse kinematics, the safety
monitor's quiet gate, and the arm below its actuator targets.

What :meth:`console.sim.world.World._move_slave` does on almost every tick, in one call instead of three
calls and their Python glue, each part the compiled form of the code that defines it:

1. the commanded pose checked rigid (:func:`console.kinematics.slave.rigid_code`), the gripper in range,
   and the inverse kinematics (:func:`console.kinematics._slave_inverse.inverse_floats`);
2. the monitor's tick with a fresh command and nothing to log
   (:func:`console.safety.monitor_floats.fresh_gate`), which rate-limits the actuator setpoint;
3. the servos, hydraulic lines and measured pose (:func:`console.sim.measure_kernel.step`).

It stops at the first part that needs the Python code, before anything changed: :data:`REFUSED` when the
pose or the gripper is refused (the Python inverse kinematics names the limit), :data:`GATE` when the
monitor has something to decide or log (the joints are solved then; the monitor's array code takes over).
:data:`DONE`: all three ran; only the delay line of the hydraulics was written (in place, as the measure
kernel does).

References: Cavusoglu 1997, chapters 3 and 4, section 4.3.
"""

from __future__ import annotations

import numpy as np

from console._jit import kernel
from console.kinematics import _slave_inverse
from console.kinematics import slave as slave_kin
from console.safety import monitor_floats
from console.sim import measure_kernel as mk
from console.sim import servo_kernel as sk

#: Answer codes of :func:`step`.
DONE, REFUSED, GATE = 0, 1, 2

#: Slots of the ``solved`` array: the inverse kinematics' ten values (theta_s1..theta_s6, t_p3, l1, l2,
#: t_p6), then the monitor's new setpoint (six actuator values).
JOINTS, SETPOINT, SOLVED_SIZE = 0, 10, 16

_rigid_code = kernel(slave_kin.rigid_code)
_gate = monitor_floats.fresh_gate_compiled


@kernel
def step(
    R_cmd, p_cmd, opening, p5, p6, lim, stage_c, gripper_offset_m, tol_rigid,
    hold, rate, tip_T, force, gate_c, dt_monitor_s,
    x, pid_c, screw_c, dt_s, line, head, wrist, lag_c, seed, tol_m, accept_m, max_iter,
):  # fmt: skip
    """``(code, T_setpoint 4x4, solved, servo state, T_measured 4x4, info)``.

    The command: tool rotation ``R_cmd`` (3x3) and tip ``p_cmd`` (3), gripper ``opening``, the previous
    setpoint's wrist ``(p5, p6)``. The monitor: its setpoint ``hold`` (empty: none yet, the measured joints
    are taken), the wrist rates ``rate`` and the measured pose ``tip_T`` of the last tick, the tissue
    ``force``, :attr:`~console.safety.monitor_floats.LimitFloats.gate` and its sample time. The rest as
    :func:`console.sim.measure_kernel.step` takes it (``x`` the servo state, which holds the measured
    screws). The last three results are empty unless ``code`` is :data:`DONE`.
    """
    T = np.zeros((4, 4))
    for i in range(3):
        T[i, 0], T[i, 1], T[i, 2], T[i, 3] = R_cmd[i, 0], R_cmd[i, 1], R_cmd[i, 2], p_cmd[i]
    T[3, 3] = 1.0
    solved = np.zeros(SOLVED_SIZE)
    servo, T_meas, info = np.empty(0), np.empty((0, 0)), np.empty(0)
    # 1. The pose, the gripper, the joints.
    code = _rigid_code(
        T[0, 0], T[0, 1], T[0, 2], T[0, 3], T[1, 0], T[1, 1], T[1, 2], T[1, 3],
        T[2, 0], T[2, 1], T[2, 2], T[2, 3], T[3, 0], T[3, 1], T[3, 2], T[3, 3], tol_rigid,
    )  # fmt: skip
    if code != slave_kin.RIGID_OK or not _slave_inverse.gripper_ok(opening, lim):
        return REFUSED, T, solved, servo, T_meas, info
    R = (T[0, 0], T[0, 1], T[0, 2], T[1, 0], T[1, 1], T[1, 2], T[2, 0], T[2, 1], T[2, 2])
    ik_code, t1, t2, t3, t4, t5, t6, tp3, l1, l2, tp6 = _slave_inverse.inverse_floats(
        R, T[0, 3], T[1, 3], T[2, 3], gripper_offset_m, True, p5, p6, lim, stage_c
    )
    if ik_code != _slave_inverse.OK:
        return REFUSED, T, solved, servo, T_meas, info
    ik = (t1, t2, t3, t4, t5, t6, tp3, l1, l2, tp6)
    for i in range(10):
        solved[JOINTS + i] = ik[i]
    # 2. The monitor: actuator values are (t_p3, l1, l2, t_p6, t_s5, t_s6).
    cmd_q = np.array([tp3, l1, l2, tp6, t5, t6])
    q = np.empty(6)
    qd = np.empty(6)
    for i in range(4):
        q[i], qd[i] = x[sk.X_LOAD + i], x[sk.V_LOAD + i]
    q[4], q[5], qd[4], qd[5] = wrist[0], wrist[1], rate[0], rate[1]
    tip = np.array([tip_T[0, 3], tip_T[1, 3], tip_T[2, 3]])
    stepped = _gate(q, qd, tip, force, cmd_q, p_cmd, q if hold.size == 0 else hold, dt_monitor_s, gate_c)
    if stepped.size == 0:
        return GATE, T, solved, servo, T_meas, info
    for i in range(6):
        solved[SETPOINT + i] = stepped[i]
    # 3. The arm tracks the new setpoint.
    servo, T_meas, info = mk.step(
        x, stepped, pid_c, screw_c, dt_s, line, head, wrist, lag_c, opening, seed, stage_c, tol_m,
        accept_m, max_iter, lim, gripper_offset_m,
    )  # fmt: skip
    return DONE, T, solved, servo, T_meas, info
