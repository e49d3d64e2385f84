"""The slave's part of the world's tick in one compiled call (:mod:`console.sim.command_kernel`), when the
states and parameters have the float form the kernel takes.

:func:`compiled_move` is what :meth:`console.sim.world.World._move_slave` tries first. It answers
:data:`~console.sim.command_kernel.DONE` when the kernel did the inverse kinematics, the monitor's quiet
tick and the arm's step (the same states as the Python steps would leave); ``GATE`` when only the inverse
kinematics was taken (the monitor's array code then decides the tick); None when the Python steps must do
everything (a simulated arm of other parameters, a device link, an e-stop, a refused pose).
"""

from __future__ import annotations

import numpy as np

from console.kinematics import slave as slave_kin
from console.safety import monitor as monitor_mod
from console.safety.monitor_floats import NONE_ACTIVE
from console.sim import command_kernel as ck
from console.sim.slave_arm import _LINE, SlaveArm

_F64 = np.dtype(np.float64)
_NO_HOLD = np.empty(0)


def _plain(a, shape: tuple[int, ...]) -> bool:
    """``a`` is a writeable C-ordered float64 array of ``shape``: the layout the kernel is compiled for."""
    if type(a) is not np.ndarray or a.shape != shape or a.dtype != _F64:
        return False
    flags = a.flags
    return flags.c_contiguous and flags.writeable


def compiled_move(w, x_new: np.ndarray, R_cmd: np.ndarray, gripper_m: float, command_time_s: float):
    """One compiled call for the slave's tick of world ``w``: ``DONE``, ``GATE`` or None (see the module)."""
    s, state = w.slave, w.monitor_state
    if type(s) is not SlaveArm or type(state) is not monitor_mod.MonitorState or type(gripper_m) is not float:
        return None
    # The monitor's quiet tick with a fresh command (monitor_floats.quiet_tick's first case).
    if w.estop_requested or state.estop or "watchdog" in state.active:
        return None
    if not (command_time_s > state.last_command_time_s and command_time_s > state.accept_after_s):
        return None
    lf = w.monitor_limits._floats
    hold = state.setpoint_jp
    if hold is None:
        hold = _NO_HOLD
    elif not _plain(hold, (6,)):
        return None
    if lf.n != 6 or not (
        _plain(x_new, (3,)) and _plain(R_cmd, (3, 3)) and _plain(s.T_measured, (4, 4))
        and _plain(w.f_tissue, (3,))
    ):  # fmt: skip
        return None
    args = _kernel_args(w, x_new, R_cmd, gripper_m, hold)
    if args is None:
        return None
    code, T, solved, servo, T_meas, info = ck.step(*args)
    if code == ck.REFUSED:
        return None
    joints = slave_kin.solved_joints(solved[ck.JOINTS : ck.SETPOINT].tolist(), gripper_m)
    s.setpoint, s.T_setpoint, s.limit = joints, T, None
    if code == ck.GATE:
        return ck.GATE
    stepped = solved[ck.SETPOINT :]
    w.monitor_state = monitor_mod._new_state(command_time_s, stepped, state, NONE_ACTIVE)
    s.target = stepped.copy()
    s._take_step(args[_ARM_LINE], servo, T_meas, info)
    return ck.DONE


#: Where :func:`_kernel_args` puts the arm's arguments (those of :func:`console.sim.measure_kernel.step`),
#: and the delay line among them.
_ARM = 15
_ARM_LINE = _ARM + 4


def _kernel_args(w, x_new, R_cmd, gripper_m: float, hold: np.ndarray) -> tuple | None:
    """The arguments of :func:`console.sim.command_kernel.step`, or None when the arm has no float form."""
    s = w.slave
    arm = s._kernel_args(None, gripper_m)
    if arm is None:
        return None
    geom, prev = s.geometry, s.setpoint.serial
    return (
        R_cmd, x_new, gripper_m, float(prev.theta_s5_rad), float(prev.theta_s6_rad), geom.limits.floats,
        geom._stage_constants, float(geom.gripper_offset_m), slave_kin.ORTHONORMAL_TOL,
        hold, s._hydro_rate, s.T_measured, w.f_tissue, w.monitor_limits._floats.gate, float(w.params.dt_s),
        # _ARM: measure_kernel.step's arguments but the target and the gripper command.
        arm[0], arm[2], arm[3], arm[4], arm[_LINE], arm[6], arm[7], arm[8], arm[10], arm[12], arm[13],
        arm[14],
    )  # fmt: skip


def warm_up(w) -> None:
    """Compile (or load) the kernel for world ``w`` now, not in its first tick: one call on a copy of the
    hydraulic delay line, no state changed."""
    if type(w.slave) is not SlaveArm or not (_plain(w.x_s, (3,)) and _plain(w.R_s, (3, 3))):
        return
    args = _kernel_args(w, w.x_s.copy(), w.R_s.copy(), float(w.slave.setpoint.gripper_opening_m), _NO_HOLD)
    if args is not None and _plain(args[11], (4, 4)) and _plain(args[12], (3,)):
        ck.step(*args[:_ARM_LINE], args[_ARM_LINE].copy(), *args[_ARM_LINE + 1 :])
