"""The slave's side of the world's tick below its controller, as one compiled kernel: the force bound, the
slave's reference dynamics, the tool orientation, the slave's tick from its Cartesian command, and the
tissue contact.

What :meth:`console.sim.world.World.step` does between the slave controller's force and the backward
channel, each part the compiled form of the float code that defines it:

1. the force bound along the inward normal of last tick's contact
   (:func:`console.safety.multidof.bound_floats`), with the operator's release of the contact phase (the
   delayed master position more than ``release_margin_m`` off the tissue, or the clutch);
2. the force clipped to the slave's limit plus the tissue's, through the mass-damper
   (:func:`console.plant._integrate.zoh_axis`), and the commanded tool orientation
   (:func:`console.sim.orientation._tool_rotation_floats`);
3. :func:`console.sim.command_kernel.step` (pose check, inverse kinematics, the monitor's quiet gate, the
   arm below its actuator targets);
4. when that ran whole (:data:`~console.sim.command_kernel.DONE`), the contact of the new tip with the
   tissue, a height field (:func:`console.plant.tissue.patch_coordinates` and its companions).

Parts 1 and 2 always run; the code of part 3 says how far it went, as in :mod:`console.sim.command_kernel`.

References: Cavusoglu 1997, chapters 3, 4 and 6 (eq. 6.4).
"""

from __future__ import annotations

import math

import numpy as np

from console._jit import kernel
from console.plant import _integrate, tissue
from console.safety import multidof
from console.sim import command_kernel as ck
from console.sim import orientation, samples

#: Slots of the ``front`` array: the bounded force (3), the contact phase and the bound's intervention
#: (1.0 or 0.0), the new tip position and velocity (3 each), the contact (:data:`~ck.DONE` only: tissue
#: force (3), penetration, outward normal (3)), whether the bound ran (1.0; 0.0: the force passed), and
#: (:data:`~ck.DONE` only) the quaternions (w, x, y, z) of the commanded and the measured tool orientation.
F_APPLIED, IN_CONTACT, INTERVENED, X_NEW, V_NEW, F_TISSUE, PENETRATION, NORMAL, BOUND_RAN = (
    0, 3, 4, 5, 8, 11, 14, 15, 18,
)  # fmt: skip
Q_CMD, Q_MEASURED, FRONT_SIZE = 19, 23, 27

#: ``surface[KIND]``: a Gaussian bump (``A`` its height, ``B`` its width squared) or a paraboloid (``A``
#: its curvature); then the patch origin (3) and ``R_fulcrum_patch`` row by row (9).
KIND, A, B, ORIGIN, R_PATCH, SURFACE_SIZE = 0, 1, 2, 3, 6, 15
BUMP, PARABOLOID = 1.0, 2.0

_bound = kernel(multidof.bound_floats)
_zoh = kernel(_integrate.zoh_axis)
_spring = kernel(tissue.spring_floats)
_coordinates = kernel(tissue.patch_coordinates)
_distance_normal = kernel(tissue.patch_distance_normal)
_bump = kernel(tissue.bump_height)
_paraboloid = kernel(tissue.paraboloid_height)
_quat = kernel(samples.quat_floats)


@kernel
def _surface_point(surface, x, y, z):
    """``(d, nx, ny, nz)``: signed distance and outward normal of a point from the height field."""
    R = (
        surface[R_PATCH], surface[R_PATCH + 1], surface[R_PATCH + 2], surface[R_PATCH + 3],
        surface[R_PATCH + 4], surface[R_PATCH + 5], surface[R_PATCH + 6], surface[R_PATCH + 7],
        surface[R_PATCH + 8],
    )  # fmt: skip
    u, v, w = _coordinates(R, surface[ORIGIN], surface[ORIGIN + 1], surface[ORIGIN + 2], x, y, z)
    if surface[KIND] == BUMP:
        h, hu, hv = _bump(u, v, surface[A], surface[B])
    else:
        h, hu, hv = _paraboloid(u, v, surface[A])
    return _distance_normal(R, w, h, hu, hv)


@kernel
def step(
    bound_on, c, in_contact, clutched, normal, v_s, f_cmd, x_master, release_margin_m, surface,
    f_limit_n, mass_kg, phi1, phi2, keep, x_s, hold_pose, R_s, q_rel, k_tissue, b_tissue,
    opening, p5, p6, lim, stage_c, gripper_offset_m, tol_rigid,
    hold, rate, tip_T, f_tissue, gate_c, dt_monitor_s,
    x, pid_c, screw_c, dt_s, line, head, wrist, lag_c, seed, tol_m, accept_m, max_iter,
):  # fmt: skip
    """``(code, front, R_cmd, T_setpoint, solved, servo state, T_measured, info)``: ``code`` and the last five
    as :func:`console.sim.command_kernel.step` gives them, ``front`` in its slots, ``R_cmd`` the commanded
    tool orientation (``R_s`` itself when ``hold_pose``).

    The bound (when ``bound_on``): its constants ``c``, last tick's phase ``in_contact``, the clutch, the
    contact ``normal`` (outward), the tip's velocity ``v_s``, the controller's force ``f_cmd``, and the
    delayed master position ``x_master`` for the release. Then the dynamics' constants
    (``keep = 1 - a phi1``), the tip ``x_s``, the master's shaft-relative orientation ``q_rel`` (w, x, y, z),
    the tissue's spring, and :func:`console.sim.command_kernel.step`'s arguments but the command pose (its
    tissue force ``f_tissue`` is the bound's and the dynamics' too).
    """
    front = np.zeros(FRONT_SIZE)
    # 1. The force bound (World._bound_force): along the inward normal, when the normal is one.
    fx, fy, fz = f_cmd[0], f_cmd[1], f_cmd[2]
    contact, hit = in_contact, False
    nx, ny, nz = normal[0], normal[1], normal[2]
    if bound_on and math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz):
        if not nx * nx + ny * ny + nz * nz < 0.25:
            release = clutched
            if not release and in_contact:
                gap = _surface_point(surface, x_master[0], x_master[1], x_master[2])[0]
                release = math.isfinite(gap) and gap > release_margin_m
            fx, fy, fz, contact, hit = _bound(
                c, in_contact, release, v_s[0], v_s[1], v_s[2], -nx, -ny, -nz,
                f_tissue[0], f_tissue[1], f_tissue[2], fx, fy, fz,
            )  # fmt: skip
            front[BOUND_RAN] = 1.0
    front[F_APPLIED], front[F_APPLIED + 1], front[F_APPLIED + 2] = fx, fy, fz
    front[IN_CONTACT] = 1.0 if contact else 0.0
    front[INTERVENED] = 1.0 if hit else 0.0
    # 2. Clipped to the slave's limit, plus the tissue force, through the mass-damper.
    applied = (fx, fy, fz)
    lim_f = f_limit_n
    p_cmd = np.empty(3)
    for i in range(3):
        f = applied[i]
        f_total = (-lim_f if f < -lim_f else lim_f if f > lim_f else f) + f_tissue[i]  # np.clip: NaN passes
        xn, vn = _zoh(x_s[i], v_s[i], f_total, mass_kg, phi1, phi2, keep)
        front[X_NEW + i], front[V_NEW + i], p_cmd[i] = xn, vn, xn
    if hold_pose:
        R_cmd = R_s
    else:
        w, qx, qy, qz = q_rel
        R_cmd = orientation._tool_rotation(p_cmd[0], p_cmd[1], p_cmd[2], w, qx, qy, qz)
    # 3. The slave's tick from that command.
    code, T, solved, servo, T_meas, info = ck.step(
        R_cmd, p_cmd, opening, p5, p6, lim, stage_c, gripper_offset_m, tol_rigid,
        hold, rate, tip_T, f_tissue, gate_c, dt_monitor_s,
        x, pid_c, screw_c, dt_s, line, head, wrist, lag_c, seed, tol_m, accept_m, max_iter,
    )  # fmt: skip
    # 4. The new tip's contact (tissue.contact's float law).
    if code == ck.DONE:
        d, n0, n1, n2 = _surface_point(surface, p_cmd[0], p_cmd[1], p_cmd[2])
        f, pen = _spring(d, n0, n1, n2, front[V_NEW], front[V_NEW + 1], front[V_NEW + 2], k_tissue, b_tissue)
        front[F_TISSUE], front[F_TISSUE + 1], front[F_TISSUE + 2] = f * n0, f * n1, f * n2
        front[PENETRATION], front[NORMAL], front[NORMAL + 1], front[NORMAL + 2] = pen, n0, n1, n2
        # The record's quaternions of the two orientations (samples.quat_wxyz).
        q = _quat(R_cmd[0, 0], R_cmd[0, 1], R_cmd[0, 2], R_cmd[1, 0], R_cmd[1, 1], R_cmd[1, 2],
                  R_cmd[2, 0], R_cmd[2, 1], R_cmd[2, 2])  # fmt: skip
        r = _quat(T_meas[0, 0], T_meas[0, 1], T_meas[0, 2], T_meas[1, 0], T_meas[1, 1], T_meas[1, 2],
                  T_meas[2, 0], T_meas[2, 1], T_meas[2, 2])  # fmt: skip
        for i in range(4):
            front[Q_CMD + i], front[Q_MEASURED + i] = q[i], r[i]
    return code, front, R_cmd, T, solved, servo, T_meas, info
