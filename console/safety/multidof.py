"""The force-bounding law on a multi-DOF manipulator, report section 6.3.

Frictionless point contact: the tissue pushes back along its normal only, so only motion along the normal
can raise the force. Written in a frame whose first axis is the inward normal, the normal row of the
dynamics is again the 1-DOF problem (6.28), ``x'' + k x / m_n = tau_n / m_n``, with

* the effective normal mass ``m_n = 1 / (n^T M~^-1 n)`` (6.27), ``M~`` the Cartesian inertia;
* the normal actuation ``tau_n = m_n n^T M~^-1 f`` of a Cartesian force ``f``;
* the direction ``f_dir = M~ n / m_n``: a Cartesian force along it changes the normal acceleration only, so
  the layer replaces the normal actuation and leaves the tangential motion exactly as commanded.

For the 2-DOF linear-joint arm (6.24) the Cartesian inertia is the joint one rotated into the surface frame
(6.25)-(6.26); for a general arm, feedback linearization (6.31) leaves ``M~ x'' + F(x) = J^-T v`` (6.32) with
the torque left after cancelling the Coriolis and gravity terms bounded by (6.33). Jacobians here are the
ordinary forward ones (``x' = J q'``, ``tau = J^T f``); the scan's "Jacobian of the inverse kinematics map" is
inconsistent with its own (6.30)-(6.31).

When the normal is unknown the report bounds the speed magnitude instead: the approach-phase law is applied
along the direction of motion, so ``F_max`` is not exceeded whichever way the surface faces.

``params.tau_max_n`` is the actuation available along the normal (:func:`normal_force_capability_n`) and
``params.m_kg`` the normal mass (:func:`normal_mass_kg`); the caller refreshes both when the arm moves.

References: Cavusoglu 1997, section 6.3, eqs. (6.24)-(6.33).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from console._jit import kernel
from console.safety.hybrid import SafetyParams, SafetyState, _constants, _flat, _step_floats, step

#: Below this speed the direction of motion is undefined and nothing can raise the force yet.
_MIN_SPEED_M_S = 1e-9


def _unit(a: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    return a / np.where(norm > 0.0, norm, 1.0)


def normal_mass_kg(m_cart: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Effective mass along the unit normal, ``1 / (n^T M~^-1 n)``, eqs. (6.27)-(6.28)."""
    n = _unit(np.asarray(normal, dtype=float))
    m_inv_n = np.linalg.solve(m_cart, n[..., None])[..., 0]
    return 1.0 / np.einsum("...i,...i->...", n, m_inv_n)


def normal_force_direction(m_cart: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Cartesian force per unit of normal actuation that leaves the tangential acceleration untouched."""
    n = _unit(np.asarray(normal, dtype=float))
    return np.einsum("...ij,...j->...i", m_cart, n) / normal_mass_kg(m_cart, n)[..., None]


def two_dof_cartesian_inertia(m1_kg: float, m2_kg: float, r_surface_base: np.ndarray) -> np.ndarray:
    """``M~ = T M T^-1`` of the 2-DOF linear-joint arm (6.24)-(6.25); ``T`` rotates base into surface frame.

    Joint 1 carries both masses along the base x axis, joint 2 only the second along y, so the joint inertia
    is ``diag(m1 + m2, m2)`` and the joints are the base coordinates of the tip.
    """
    t = np.asarray(r_surface_base, dtype=float)
    return t @ np.diag([m1_kg + m2_kg, m2_kg]) @ t.T


def available_joint_torque(tau_max: np.ndarray, jacobian: np.ndarray, bias_sup_n: float) -> np.ndarray:
    """Joint torque left for the layer after feedback linearization, eq. (6.33).

    ``tau_max - sigma_max(J^T) sup ||C~ x' + N~||``: the linearizing torque ``J^T (C~ x' + N~)`` (6.31) can
    take at most that much from any joint. Conservative, as the report notes.
    """
    sigma = np.linalg.svd(np.asarray(jacobian, dtype=float), compute_uv=False)[..., 0]
    return np.maximum(np.asarray(tau_max, dtype=float) - sigma[..., None] * bias_sup_n, 0.0)


def normal_force_capability_n(
    tau_avail: np.ndarray, jacobian: np.ndarray, m_cart: np.ndarray, normal: np.ndarray
) -> np.ndarray:
    """Largest normal actuation ``tau_m`` the joints can always produce along ``f_dir``.

    The joint torque for a normal actuation ``c`` is ``c J^T f_dir``; every joint must stay within its
    available torque, so ``tau_m = min_i tau_avail_i / |(J^T f_dir)_i|``.
    """
    f_dir = normal_force_direction(m_cart, normal)
    per_joint = np.abs(np.einsum("...ji,...j->...i", np.asarray(jacobian, dtype=float), f_dir))
    ratio = np.where(
        per_joint > 0.0, np.asarray(tau_avail) / np.where(per_joint > 0.0, per_joint, 1.0), np.inf
    )
    return np.min(ratio, axis=-1)


def normal_coordinates(p_tip_m, v_tip_m_s, normal, surface_point_m, f_contact_n) -> dict[str, np.ndarray]:
    """The tool tip in the 1-DOF coordinates of the law, for the state point and the log.

    ``distance_m``: signed distance to the surface along the normal (negative: penetration); ``v_normal``:
    velocity into the surface; ``f_normal``: contact force magnitude along the normal (the tissue pushes
    along ``-n``).
    """
    n = _unit(np.asarray(normal, dtype=float))
    gap = np.asarray(surface_point_m, dtype=float) - np.asarray(p_tip_m, dtype=float)
    return {
        "distance_m": np.einsum("...i,...i->...", gap, n),
        "v_normal_m_s": np.einsum("...i,...i->...", np.asarray(v_tip_m_s, dtype=float), n),
        "f_normal_n": np.maximum(-np.einsum("...i,...i->...", np.asarray(f_contact_n, dtype=float), n), 0.0),
    }


def filter_cartesian(
    p: SafetyParams,
    state: SafetyState,
    v_tip_m_s,
    normal,
    f_contact_n,
    f_cmd_n,
    dt_s: float,
    *,
    m_cart: np.ndarray | None = None,
    release=False,
) -> tuple[np.ndarray, SafetyState, np.ndarray | np.bool_]:
    """Bound the contact force of a tool tip: ``(f_applied_n, new_state, intervened)``.

    ``v_tip_m_s``, ``f_contact_n`` (force of the tissue on the tip) and ``f_cmd_n`` (commanded Cartesian
    force) are ``(*batch, d)``; ``normal`` is the inward unit normal ``(*batch, d)``, or None when unknown.
    ``m_cart`` (``(d, d)``, one for the whole batch, with a single normal ``(d,)``) is the Cartesian inertia;
    None means isotropic with mass ``p.m_kg``.

    Unknown normal (report 6.3): in free space the speed magnitude is bounded (the approach law along the
    direction of motion); once the tip touches, a frictionless contact force points along the normal, so
    the normal is taken from it and the full law applies. Give ``p.m_kg`` the largest Cartesian mass then:
    the heaviest direction brakes slowest. The free-space tightening covers the force along the motion;
    a command's component across the motion is not bounded before touch-down (within 1 % at 20 kHz).
    """
    if normal is not None and m_cart is None:
        fast = _filter_floats(p, state, v_tip_m_s, normal, f_contact_n, f_cmd_n, dt_s, release)
        if fast is not None:
            fx, fy, fz, new_state, hit = fast
            return np.array([fx, fy, fz]), new_state, np.True_ if hit else np.False_
    v = np.asarray(v_tip_m_s, dtype=float)
    f_cmd = np.asarray(f_cmd_n, dtype=float)
    f_env = np.asarray(f_contact_n, dtype=float)
    if normal is not None:
        n = np.asarray(normal, dtype=float)
        return _filter_normal(p, state, v, n, f_env, f_cmd, dt_s, m_cart, release)
    if m_cart is not None:
        raise ValueError("with an unknown normal pass the largest Cartesian mass as p.m_kg, not m_cart")
    f_mag = np.linalg.norm(f_env, axis=-1)
    touching = f_mag > 0.0
    n_est = -f_env / np.where(touching, f_mag, 1.0)[..., None]
    n_est = np.where(touching[..., None], n_est, _unit(v))
    f_n, st_n, hit_n = _filter_normal(p, state, v, n_est, f_env, f_cmd, dt_s, None, release)
    f_s, hit_s = _filter_speed(p, v, f_cmd, dt_s)
    in_contact = np.where(touching, st_n.in_contact, state.in_contact & ~np.asarray(release, dtype=bool))
    return np.where(touching[..., None], f_n, f_s), SafetyState(in_contact), np.where(touching, hit_n, hit_s)


def _filter_normal(p, state, v, normal, f_env, f_cmd, dt_s, m_cart, release):
    """The 1-DOF law on the normal row (6.28); the tangential actuation is left as commanded.

    The projection onto the normal and back is :func:`_to_normal` and :func:`_from_normal`, tip by tip; the
    law between them is :func:`console.safety.hybrid.step`, whichever form the parameters ask for."""
    vb, nb, eb, cb = np.broadcast_arrays(v, normal, f_env, f_cmd)
    batch, d = vb.shape[:-1], vb.shape[-1]
    x = np.empty((*batch, _ROWS, d))
    x[..., _V, :], x[..., _N, :], x[..., _E, :], x[..., _CMD, :] = vb, nb, eb, cb
    pn = p
    if m_cart is not None:
        n = _unit(np.asarray(normal, dtype=float))
        if n.ndim != 1 or not np.linalg.norm(n) > 0.0:
            raise ValueError(f"with m_cart the normal must be one nonzero vector (d,), got {normal!r}")
        m_n = float(normal_mass_kg(m_cart, n))
        pn = replace(p, m_kg=m_n)
        x[..., _W, :] = m_n * np.linalg.solve(m_cart, n)  # tau_n = m_n n^T M~^-1 f (M~ symmetric)
        x[..., _DIR, :] = normal_force_direction(m_cart, n)
    rows = x.reshape(-1, _ROWS, d)
    coords = np.empty((rows.shape[0], 4))
    _to_normal_rows(rows, m_cart is None, coords)
    vn, fn, cmd_n = (coords[:, i].reshape(batch) for i in (0, 1, 3))
    tau, new_state, intervened = step(pn, state, vn, fn, cmd_n, dt_s, release=release)
    out = np.empty((rows.shape[0], d))
    _from_normal_rows(rows, _flat(np.asarray(tau, dtype=float), batch), coords[:, 2].copy(), out)
    return out.reshape(*batch, d), new_state, intervened


#: Rows of the projection's working block, one vector of the tip's dimension each: velocity, normal (made
#: unit), environment force, command (zeroed when not finite), the weights of the normal actuation
#: ``tau_n = w . f`` and the force direction of a unit of it (both the unit normal for an isotropic mass).
_V, _N, _E, _CMD, _W, _DIR, _ROWS = range(7)


def _to_normal(x, isotropic: bool) -> tuple[float, float, float, float]:
    """The tip's block ``x`` (rows :data:`_V` ...) in the law's coordinates ``(v_normal, f_normal, tau_cmd,
    cmd_normal)``: velocity into the surface, contact force along the normal (the tissue pushes along
    ``-n``), the command's normal actuation, and that actuation as the law takes it (NaN for a command not
    finite). Makes the normal unit, zeroes a non-finite command and fills the isotropic rows (in place)."""
    d = x.shape[1]
    s = x[_N, 0] * x[_N, 0]
    for i in range(1, d):
        s += x[_N, i] * x[_N, i]
    norm = math.sqrt(s)
    if norm > 0.0:
        for i in range(d):
            x[_N, i] = x[_N, i] / norm
    if isotropic:  # m n^T M^-1 f with M = m I, and the force along n
        for i in range(d):
            x[_W, i] = x[_N, i]
            x[_DIR, i] = x[_N, i]
    finite = True
    for i in range(d):
        finite = finite and math.isfinite(x[_CMD, i])
    if not finite:
        for i in range(d):
            x[_CMD, i] = 0.0
    tau_cmd, e_n, v_n = x[_CMD, 0] * x[_W, 0], x[_E, 0] * x[_N, 0], x[_V, 0] * x[_N, 0]
    for i in range(1, d):
        tau_cmd += x[_CMD, i] * x[_W, i]
        e_n += x[_E, i] * x[_N, i]
        v_n += x[_V, i] * x[_N, i]
    f_n = -e_n
    f_n = f_n if f_n >= 0.0 or f_n != f_n else 0.0  # np.maximum(-e.n, 0): a NaN stays
    return v_n, f_n, tau_cmd, tau_cmd if finite else math.nan


def _from_normal(x, tau: float, tau_cmd: float, out) -> None:
    """The Cartesian force of the law's normal actuation ``tau``: the command with its normal actuation
    ``tau_cmd`` replaced, along the force direction (written into ``out``)."""
    delta = tau - tau_cmd
    for i in range(x.shape[1]):
        out[i] = x[_CMD, i] + delta * x[_DIR, i]


_to_normal = kernel(_to_normal)
_from_normal = kernel(_from_normal)


@kernel
def _to_normal_rows(rows, isotropic, coords):
    """:func:`_to_normal` of every tip's block, into the rows of ``coords``."""
    for r in range(rows.shape[0]):
        coords[r, 0], coords[r, 1], coords[r, 2], coords[r, 3] = _to_normal(rows[r], isotropic)


@kernel
def _from_normal_rows(rows, tau, tau_cmd, out):
    """:func:`_from_normal` of every tip, into the rows of ``out``."""
    for r in range(rows.shape[0]):
        _from_normal(rows[r], tau[r], tau_cmd[r], out[r])


def filter_cartesian_floats(
    p: SafetyParams,
    state: SafetyState,
    v_tip_m_s,
    normal,
    f_contact_n,
    f_cmd_n,
    dt_s: float,
    *,
    release=False,
) -> tuple[tuple[float, float, float], SafetyState, bool]:
    """:func:`filter_cartesian` for one tool tip with an isotropic mass and a known normal, in and out as
    floats: ``((fx, fy, fz), new_state, intervened)``. The vectors are 3-tuples or lists of floats, or
    ``(3,)`` arrays; the result is that of ``filter_cartesian`` to the bit."""
    fast = _filter_floats(p, state, v_tip_m_s, normal, f_contact_n, f_cmd_n, dt_s, release)
    if fast is None:
        f, new_state, hit = filter_cartesian(p, state, v_tip_m_s, normal, f_contact_n, f_cmd_n, dt_s,
                                             release=release)  # fmt: skip
        fx, fy, fz = f.tolist()
        return (fx, fy, fz), new_state, bool(hit)
    fx, fy, fz, new_state, hit = fast
    return (fx, fy, fz), new_state, hit


_F64 = np.dtype(np.float64)


def _three(a) -> list[float] | tuple[float, ...] | None:
    """A float64 array ``(3,)`` as a list, a list or tuple of three floats as it is; else None."""
    if type(a) is np.ndarray:
        return a.tolist() if a.shape == (3,) and a.dtype == _F64 else None
    if (type(a) is tuple or type(a) is list) and len(a) == 3:
        x, y, z = a
        return a if type(x) is float and type(y) is float and type(z) is float else None
    return None


def _filter_floats(p, state, v, normal, f_env, f_cmd, dt_s, release):
    """:func:`_filter_normal` for one tool tip with an isotropic mass and the sampled law (the loop's case,
    every tick), by the same projection with the law's float form between: ``(fx, fy, fz, new_state,
    intervened)``, or None where the float law does not apply (see :func:`console.safety.hybrid.step_floats`)
    or the inputs are not three floats each."""
    c = _constants(p, dt_s)
    if not c[12]:  # disabled, unsampled or smoothed: the array law
        return None
    if not c[13]:
        p.check_dt(dt_s)  # raises, as the array law does
    in_contact = state.in_contact
    kind = type(in_contact)
    if not (kind is np.bool_ or kind is bool or (kind is np.ndarray and in_contact.ndim == 0)):
        return None
    if type(release) is not bool:
        if np.ndim(release):
            return None
        release = bool(release)
    v, normal, f_env, f_cmd = _three(v), _three(normal), _three(f_env), _three(f_cmd)
    if v is None or normal is None or f_env is None or f_cmd is None:
        return None
    x = np.array([v, normal, f_env, f_cmd, _ZERO3, _ZERO3])
    v_n, f_n, tau_cmd, cmd_n = _to_normal(x, True)
    tau, contact, hit = _step_floats(c, bool(in_contact), v_n, f_n, cmd_n, release)
    out = np.empty(3)
    _from_normal(x, tau, tau_cmd, out)
    if in_contact is not (np.True_ if contact else np.False_) or type(state) is not SafetyState:
        state = SafetyState(np.True_ if contact else np.False_)
    fx, fy, fz = out.tolist()
    return fx, fy, fz, state, hit


_ZERO3 = (0.0, 0.0, 0.0)


def _filter_speed(p: SafetyParams, v, f_cmd, dt_s):
    """Free space, normal unknown: the approach-phase law along the direction of motion (report 6.3).

    Whatever way the surface faces, the speed into it is at most the speed, so holding the speed below the
    approach bound keeps every touch-down below ``F_max``. Standing still (no direction) the command passes.
    """
    speed = np.linalg.norm(v, axis=-1)
    moving = speed > _MIN_SPEED_M_S
    u = np.where(moving[..., None], v / np.where(moving, speed, 1.0)[..., None], 0.0)
    free = SafetyState(np.zeros(speed.shape, dtype=bool))
    pu = replace(p, maintain_contact=False)
    f_out, _, intervened = _filter_normal(pu, free, v, u, np.zeros_like(v), f_cmd, dt_s, None, False)
    return f_out, intervened & (moving | ~np.all(np.isfinite(f_cmd), axis=-1))
