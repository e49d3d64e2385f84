"""The slave's part of the world's tick in compiled calls, when the states and parameters have the float
form the kernels take.

:func:`slave_side` is what :meth:`console.sim.world.World.step` tries first: everything below the slave
controller in one call of :mod:`console.sim.slave_kernel`. When that cannot be taken (a plane or mesh
tissue, parameters without a float form), :meth:`~console.sim.world.World._move_slave` tries
:func:`compiled_move`, the part from the Cartesian command down (:mod:`console.sim.command_kernel`). Both
answer :data:`~console.sim.command_kernel.DONE` when the kernel did the inverse kinematics, the monitor's
quiet tick and the arm's step (the same states as the Python steps would leave); ``GATE`` when only the
inverse kinematics was taken (the monitor's array code then decides the tick); None when the Python steps
must do that part (a device link, an e-stop, a refused pose).
"""

from __future__ import annotations

import operator

import numpy as np

from console._jit import kernel_layout
from console.kinematics import slave as slave_kin
from console.plant import _integrate
from console.plant import tissue as tissue_mod
from console.safety import hybrid as hybrid_mod
from console.safety import monitor as monitor_mod
from console.safety.hybrid import SafetyState
from console.safety.monitor_floats import NONE_ACTIVE
from console.sim import command_kernel as ck
from console.sim import slave_kernel as sk
from console.sim.slave_arm import SlaveArm

#: The mapped master this far outside the tissue ends the safety layer's contact phase (see
#: ``World._operator_leaves``; ``console.sim.world.RELEASE_MARGIN_M`` is this value).
RELEASE_MARGIN_M = 0.002

_NO_HOLD = np.empty(0)
_plain = kernel_layout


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


#: Where :func:`_kernel_args` puts the delay line.
_ARM_LINE = 19


def _kernel_args(w, x_new, R_cmd, gripper_m: float, hold: np.ndarray) -> tuple | None:
    """The arguments of :func:`console.sim.command_kernel.step`, or None when the arm has no float form."""
    tail = _command_tail(w, _constants(w)[0], gripper_m, hold)
    return None if tail is None else (R_cmd, x_new, *tail)


def _command_tail(w, consts: tuple | None, gripper_m: float, hold: np.ndarray) -> tuple | None:
    """:func:`_kernel_args` from the gripper opening on (what the slave kernel passes on), with the command
    part of :func:`_constants`; None without a float form."""
    s = w.slave
    state = s._kernel_state()
    if consts is None or state is None:
        return None
    lim, stage_c, offset, gate, dt_monitor, pid_c, screw_c, dt, lag, tol_m, accept_m, max_iter = consts
    x, line, head, wrist, seed = state
    prev = s.setpoint.serial
    return (
        gripper_m, float(prev.theta_s5_rad), float(prev.theta_s6_rad), lim, stage_c, offset,
        slave_kin.ORTHONORMAL_TOL, hold, s._hydro_rate, s.T_measured, w.f_tissue, gate, dt_monitor,
        x, pid_c, screw_c, dt, line, head, wrist, lag, seed, tol_m, accept_m, max_iter,
    )  # fmt: skip


def _constants(w) -> tuple:
    """``(command, side)``: the parameters :func:`_command_tail` and :func:`_side_args` pass, each None
    without a float form; kept until the world's parameters, config, tissue surface or monitor limits or the
    arm's parameters are replaced (all immutable)."""
    s = w.slave
    key = (w.params, w.config, w.surface, w.monitor_limits, s.geometry, s.servo, s.screw_params,
           s.hydraulic_params, s.dt_s)  # fmt: skip
    cached = w.__dict__.get("_kernel_constants")
    if cached is not None and all(map(operator.is_, cached[0], key)):
        return cached[1]
    value = (_build_command_constants(w), _build_side_constants(w))
    w._kernel_constants = (key, value)
    return value


def _build_command_constants(w) -> tuple | None:
    arm = w.slave._kernel_constants()
    if arm is None:
        return None
    pid_c, screw_c, dt, lag, stage_c, tol_m, accept_m, max_iter, lim, offset = arm
    gate, dt_monitor = w.monitor_limits._floats.gate, float(w.params.dt_s)
    return lim, stage_c, offset, gate, dt_monitor, pid_c, screw_c, dt, lag, tol_m, accept_m, max_iter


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


#: Where :func:`_side_args` puts :func:`_command_tail`, and the delay line in it.
_SIDE_CMD = 21
_SIDE_LINE = _SIDE_CMD + _ARM_LINE - 2


def _side_args(w, f_s, hold_pose: bool, row, gripper_m: float, hold: np.ndarray) -> tuple | None:
    """The arguments of :func:`console.sim.slave_kernel.step`, or None when the states or parameters have no
    float form there."""
    command, k = _constants(w)
    if k is None:
        return None
    safety, in_contact = w.safety_state, w.safety_state.in_contact
    kind = type(in_contact)  # as multidof._filter_floats takes it
    if type(safety) is not SafetyState or not (
        kind is np.bool_ or kind is bool or (kind is np.ndarray and in_contact.ndim == 0)
    ):
        return None
    x_s, v_s, normal = w.x_s, w.v_s, w.contact.normal
    if not (
        _plain(f_s, (3,)) and _plain(x_s, (3,)) and _plain(v_s, (3,)) and _plain(w.f_tissue, (3,))
        and _plain(normal, (3,)) and _plain(w.R_s, (3, 3))
    ):  # fmt: skip
        return None
    tail = _command_tail(w, command, gripper_m, hold)
    if tail is None:
        return None
    bound_on, c, surface, f_limit, mass, phi1, phi2, keep, k_t, b_t = k
    m = w.msg_from_master
    return (
        bound_on, c, bool(in_contact), bool(w.clutched), normal, v_s, f_s,
        (float(m[0, 0]), float(m[1, 0]), float(m[2, 0])), RELEASE_MARGIN_M, surface,
        f_limit, mass, phi1, phi2, keep, x_s, bool(hold_pose), w.R_s, (row[0], row[1], row[2], row[3]),
        k_t, b_t,
        *tail,  # _SIDE_CMD: the command kernel's arguments from the opening on
    )  # fmt: skip


def _build_side_constants(w) -> tuple | None:
    surface = _surface_floats(w.surface)
    if surface is None:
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
    keep = 1.0 - a * phi1
    return bound_on, c, surface, float(p.slave_force_limit_n), mass, phi1, phi2, keep, float(k), float(b)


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
