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
from console.plant import _integrate
from console.plant import tissue as tissue_mod
from console.safety import hybrid as hybrid_mod
from console.safety import monitor as monitor_mod
from console.safety.hybrid import SafetyState
from console.safety.monitor_floats import NONE_ACTIVE
from console.sim import command_kernel as ck
from console.sim import slave_kernel as sk
from console.sim.slave_arm import _LINE, SlaveArm

#: The mapped master this far outside the tissue ends the safety layer's contact phase (see
#: ``World._operator_leaves``; ``console.sim.world.RELEASE_MARGIN_M`` is this value).
RELEASE_MARGIN_M = 0.002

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
    hold = _monitor_hold(w, gripper_m, command_time_s)
    if hold is None or not (_plain(x_new, (3,)) and _plain(R_cmd, (3, 3)) and _plain(w.f_tissue, (3,))):
        return None
    args = _kernel_args(w, x_new, R_cmd, gripper_m, hold)
    if args is None:
        return None
    code, T, solved, servo, T_meas, info = ck.step(*args)
    return _take(w, code, T, solved, servo, T_meas, info, args[_ARM_LINE], gripper_m, command_time_s)


def _monitor_hold(w, gripper_m, command_time_s: float) -> np.ndarray | None:
    """The monitor's setpoint as the kernel takes it (empty: none yet), when the tick is the kernel's case:
    a simulated arm, no e-stop, a fresh command (monitor_floats.quiet_tick's first case); else None."""
    s, state = w.slave, w.monitor_state
    if type(s) is not SlaveArm or type(state) is not monitor_mod.MonitorState or type(gripper_m) is not float:
        return None
    if w.estop_requested or state.estop or "watchdog" in state.active:
        return None
    if not (command_time_s > state.last_command_time_s and command_time_s > state.accept_after_s):
        return None
    if w.monitor_limits._floats.n != 6 or not _plain(s.T_measured, (4, 4)):
        return None
    hold = state.setpoint_jp
    if hold is None:
        return _NO_HOLD
    return hold if _plain(hold, (6,)) else None


def _take(w, code, T, solved, servo, T_meas, info, line, gripper_m: float, command_time_s: float):
    """The slave's and the monitor's states after :func:`console.sim.command_kernel.step`, as the Python steps
    leave them: ``DONE``, ``GATE`` (the joints solved), or None (refused: nothing changed)."""
    if code == ck.REFUSED:
        return None
    s = w.slave
    joints = slave_kin.solved_joints(solved[ck.JOINTS : ck.SETPOINT].tolist(), gripper_m)
    s.setpoint, s.T_setpoint, s.limit = joints, T, None
    if code == ck.GATE:
        return ck.GATE
    stepped = solved[ck.SETPOINT :]
    w.monitor_state = monitor_mod._new_state(command_time_s, stepped, w.monitor_state, NONE_ACTIVE)
    s.target = stepped.copy()
    s._take_step(line, servo, T_meas, info)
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
    """Compile (or load) the kernels for world ``w`` now, not in its first tick: one call of each on a copy
    of the hydraulic delay line, no state changed."""
    if type(w.slave) is not SlaveArm or not (_plain(w.x_s, (3,)) and _plain(w.R_s, (3, 3))):
        return
    opening = float(w.slave.setpoint.gripper_opening_m)
    args = _kernel_args(w, w.x_s.copy(), w.R_s.copy(), opening, _NO_HOLD)
    if args is not None and _plain(args[11], (4, 4)) and _plain(args[12], (3,)):
        ck.step(*args[:_ARM_LINE], args[_ARM_LINE].copy(), *args[_ARM_LINE + 1 :])
    args = _side_args(w, np.zeros(3), False, [1.0, 0.0, 0.0, 0.0], opening, _NO_HOLD)
    if args is not None:
        sk.step(*args[:_SIDE_LINE], args[_SIDE_LINE].copy(), *args[_SIDE_LINE + 1 :])


# The slave's side below its controller in one call (console.sim.slave_kernel) ---------------------------

#: The force bound's constants when it is off: the kernel's one signature (the values are not read).
_NO_BOUND = (*(0.0,) * 10, False, 0.0, False, False)


def slave_side(w, f_s: np.ndarray, hold_pose: bool, row: list, gripper_m: float, command_time_s: float):
    """The rest of world ``w``'s slave side after the controller's force ``f_s`` (the force bound, the
    slave's dynamics, the tool orientation, :func:`compiled_move`'s part and the tissue contact) in one
    compiled call, with the states the Python steps of :meth:`~console.sim.world.World.step` leave; False
    (nothing changed) when the states or parameters have no float form there. ``row`` is the master
    message's orientation row (quaternion, gripper, send time) as floats."""
    hold = _monitor_hold(w, gripper_m, command_time_s)
    args = None if hold is None else _side_args(w, f_s, hold_pose, row, gripper_m, hold)
    if args is None:
        return False
    normal, in_contact = w.contact.normal, w.safety_state.in_contact
    line = args[_SIDE_LINE]
    kept = line.copy()  # the kernel's only write; put back if it raises
    try:
        code, front, R_out, T, solved, servo, T_meas, info = sk.step(*args)
    except ArithmeticError:
        # The Python steps raise it again, from the step that meets it, with the states that step leaves.
        line[...] = kept
        return False
    fr = front.tolist()
    # 1. The force bound, as World._bound_force leaves it.
    if fr[sk.BOUND_RAN]:
        contact, hit = fr[sk.IN_CONTACT] == 1.0, fr[sk.INTERVENED] == 1.0
        if in_contact is not (np.True_ if contact else np.False_):
            w.safety_state = SafetyState(np.True_ if contact else np.False_)
        f = (fr[0], fr[1], fr[2])
        if hit and not w.safety_active:
            n = normal.tolist()
            w._log_force_bound(f_s, (-n[0], -n[1], -n[2]), f)
        w.f_applied, w.safety_active = np.array(f), hit
    else:
        w.f_applied, w.safety_active = f_s, False
    # 2. The slave's new reference and the command.
    x_new, v_new = np.array(fr[sk.X_NEW : sk.V_NEW]), np.array(fr[sk.V_NEW : sk.F_TISSUE])
    R_cmd = w.R_s if hold_pose else R_out
    done = _take(w, code, T, solved, servo, T_meas, info, args[_SIDE_LINE], gripper_m, command_time_s)
    if done != ck.DONE:
        w._move_slave(x_new, v_new, R_cmd, gripper_m, command_time_s, done=done)
        w._touch()
        return True
    w._moved(x_new, v_new, R_cmd)
    q = fr[sk.Q_CMD : sk.FRONT_SIZE]
    # For the record row, while these are the poses (the measured one is T_meas unless the Python checks
    # of the stage solve took over).
    w._record_quats = (R_cmd, tuple(q[:4]), T_meas, tuple(q[4:]))
    # 3. The contact of the new tip, as tissue.contact gives it.
    pen = fr[sk.PENETRATION]
    w.contact = tissue_mod.Contact(
        np.array(fr[sk.F_TISSUE : sk.PENETRATION]), np.float64(pen), np.array(fr[sk.NORMAL : sk.BOUND_RAN]),
        np.bool_(pen > 0),
    )  # fmt: skip
    w.f_tissue = w.contact.force_n
    return True


#: Where :func:`_side_args` puts :func:`_kernel_args`' arguments from the gripper opening on (all but the
#: tissue force), and the delay line among them.
_SIDE_CMD = 22
_SIDE_LINE = _SIDE_CMD + _ARM_LINE - 3


def _side_args(w, f_s, hold_pose: bool, row, gripper_m: float, hold: np.ndarray) -> tuple | None:
    """The arguments of :func:`console.sim.slave_kernel.step`, or None when the states or parameters have no
    float form there."""
    k = _side_constants(w)
    if k is None:
        return None
    safety, in_contact = w.safety_state, w.safety_state.in_contact
    kind = type(in_contact)  # as multidof._filter_floats takes it
    if type(safety) is not SafetyState or not (
        kind is np.bool_ or kind is bool or (kind is np.ndarray and in_contact.ndim == 0)
    ):
        return None
    s, x_s, v_s, f_tissue, normal = w.slave, w.x_s, w.v_s, w.f_tissue, w.contact.normal
    if not (
        _plain(f_s, (3,)) and _plain(x_s, (3,)) and _plain(v_s, (3,)) and _plain(f_tissue, (3,))
        and _plain(normal, (3,)) and _plain(w.R_s, (3, 3))
    ):  # fmt: skip
        return None
    state = s._kernel_state()
    if state is None:
        return None
    x, line, head, wrist, seed = state
    (bound_on, c, surface, f_limit, mass, phi1, phi2, keep, k_t, b_t, lim, stage_c, offset, gate, dt_monitor,
     pid_c, screw_c, dt, lag, tol_m, accept_m, max_iter) = k  # fmt: skip
    m, prev = w.msg_from_master, s.setpoint.serial
    return (
        bound_on, c, bool(in_contact), bool(w.clutched), normal, v_s, f_tissue, f_s,
        (float(m[0, 0]), float(m[1, 0]), float(m[2, 0])), RELEASE_MARGIN_M, surface,
        f_limit, mass, phi1, phi2, keep, x_s, bool(hold_pose), w.R_s, (row[0], row[1], row[2], row[3]),
        k_t, b_t,
        # _SIDE_CMD: the command kernel's arguments from the opening on, without the tissue force.
        gripper_m, float(prev.theta_s5_rad), float(prev.theta_s6_rad), lim, stage_c, offset,
        slave_kin.ORTHONORMAL_TOL, hold, s._hydro_rate, s.T_measured, gate, dt_monitor,
        x, pid_c, screw_c, dt, line, head, wrist, lag, seed, tol_m, accept_m, max_iter,
    )  # fmt: skip


def _side_constants(w) -> tuple | None:
    """The parameters :func:`_side_args` passes, kept until the world's parameters, config, tissue surface,
    monitor limits or the arm's parameters are replaced (all immutable); None without a float form."""
    s = w.slave
    key = (w.params, w.config, w.surface, w.monitor_limits, s.geometry, s.servo, s.screw_params,
           s.hydraulic_params, s.dt_s)  # fmt: skip
    cached = w.__dict__.get("_side_constants")
    if cached is not None:
        old = cached[0]
        if (
            old[0] is key[0] and old[1] is key[1] and old[2] is key[2] and old[3] is key[3]
            and old[4] is key[4] and old[5] is key[5] and old[6] is key[6] and old[7] is key[7]
            and old[8] is key[8]
        ):  # fmt: skip
            return cached[1]
    consts = _build_side_constants(w)
    w._side_constants = (key, consts)
    return consts


def _build_side_constants(w) -> tuple | None:
    surface = _surface_floats(w.surface)
    arm = w.slave._kernel_constants()
    if surface is None or arm is None:
        return None
    tissue = w._tissue_params()
    k, b = tissue.stiffness_n_per_m, tissue.damping_n_s_per_m
    if not (isinstance(k, float | int) and isinstance(b, float | int)):
        return None
    p = w.params
    bound_on = bool(w.config.safety.enabled)
    c = hybrid_mod._constants(w._safety_params(), p.dt_s) if bound_on else _NO_BOUND
    if not (c[12] and c[13]) and bound_on:  # the array law (or its error) decides
        return None
    mass, damping = float(p.slave_mass_kg), float(p.slave_damping_n_s_per_m)
    a, phi1, phi2 = _integrate._coefficients(mass, damping, float(p.dt_s))
    pid_c, screw_c, dt, lag, stage_c, tol_m, accept_m, max_iter, lim, offset = arm
    return (
        bound_on, c, surface, float(p.slave_force_limit_n), mass, phi1, phi2, 1.0 - a * phi1, float(k),
        float(b), lim, stage_c, offset, w.monitor_limits._floats.gate, float(p.dt_s), pid_c, screw_c, dt, lag,
        tol_m, accept_m, max_iter,
    )  # fmt: skip


def _surface_floats(surface) -> np.ndarray | None:
    """The tissue surface as :mod:`console.sim.slave_kernel` takes it (a height field of float parameters),
    made once per surface object; None for another kind (a plane, a mesh, free space)."""
    cached = _SURFACES.get(id(surface))
    if cached is not None and cached[0] is surface:
        return cached[1]
    kind = type(surface)
    if kind is tissue_mod.BumpPatch and type(surface.height_m) is float and type(surface.width_m) is float:
        head = (sk.BUMP, surface.height_m, surface.width_m**2)
        if not head[2] > 0.0:  # a division by zero in the contact, after the arm's step: Python's
            return None
    elif kind is tissue_mod.ParaboloidPatch and type(surface.curvature_per_m) is float:
        head = (sk.PARABOLOID, surface.curvature_per_m, 0.0)
    else:
        return None
    floats = np.array([*head, *surface._origin, *surface._R_flat], dtype=float)
    floats.flags.writeable = False
    if len(_SURFACES) > 64:
        _SURFACES.clear()
    _SURFACES[id(surface)] = (surface, floats)
    return floats


_SURFACES: dict[int, tuple] = {}
