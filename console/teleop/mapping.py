"""Master-to-slave mapping: registration, motion and force scaling, clutch.

Frames: ``master`` is the master device's base frame, ``view`` the frame of the image the surgeon looks at
(x right, y down, z into the scene, like the camera that takes it), ``cam`` the laparoscope camera and
``slave`` the slave's base frame (fulcrum frame). The surgeon's console is built so that the display shows
``cam`` as ``view``; registering the handle to the view then makes the mapping spatially consistent: a
handle displacement that is "right" in the view moves the tool right in the image,

    dp_slave = s * R_slave_cam @ R_view_master @ dp_master        (R_slave_master = R_slave_cam R_view_master)

with motion scale ``s`` (default 1/3: the tool moves a third of the hand). Forces go back through the
transpose and the force scale: ``f_master = k_f * R_slave_master.T @ f_slave`` with ``k_f = 1/s`` by default,
so the operator feels the tissue's own stiffness (``k_f / s`` times the power: scaled teleoperation is
active unless ``k_f = s``, which the passivity layer or the force bound must absorb). Orientation is not
scaled: the tool turns as the handle turns, seen in the same registered frame.

Clutch: while the clutch is pressed the slave command holds; on release the offsets are re-anchored at the
current handle pose and the held command, so the command continues from where it stopped (no jump).

Shapes: positions ``(*batch, 3)``, rotations ``(*batch, 3, 3)``. The state is a small immutable record.
References: Cavusoglu 1997 ch. 1 and 5 (spatially consistent master); the dVRK clutch and registration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from console._jit import kernel

#: Default motion scaling, slave displacement per master displacement (the report's workstation: 1:3).
MOTION_SCALE = 1.0 / 3.0


@dataclass(frozen=True)
class Mapping:
    """Fixed registration and scaling. ``R_slave_master`` maps master-frame vectors into the slave frame."""

    R_slave_master: np.ndarray
    motion_scale: float = MOTION_SCALE
    force_scale: float | None = None  # default 1 / motion_scale

    def __post_init__(self) -> None:
        r = np.asarray(self.R_slave_master, dtype=float)
        if r.shape[-2:] != (3, 3) or not np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-9):
            raise ValueError("R_slave_master must be a rotation matrix, shape (*, 3, 3)")
        if not np.allclose(np.linalg.det(r), 1.0, atol=1e-9):
            raise ValueError("R_slave_master must be a proper rotation (det = +1)")
        if not self.motion_scale > 0 or (self.force_scale is not None and not self.force_scale > 0):
            raise ValueError("motion_scale and force_scale must be positive")

    @property
    def k_force(self) -> float:
        return 1.0 / self.motion_scale if self.force_scale is None else self.force_scale


def registration(R_slave_cam: np.ndarray, R_view_master: np.ndarray) -> np.ndarray:
    """``R_slave_master`` that makes the handle move the tool as seen through the camera."""
    return np.asarray(R_slave_cam) @ np.asarray(R_view_master)


class ClutchState(NamedTuple):
    """Anchors of the relative mapping, and whether the clutch is pressed (slave holding)."""

    clutched: bool
    p_master_anchor: np.ndarray  # (*batch, 3) handle position at the last re-anchor
    R_master_anchor: np.ndarray  # (*batch, 3, 3)
    p_slave_anchor: np.ndarray  # (*batch, 3) slave command at the last re-anchor
    R_slave_anchor: np.ndarray  # (*batch, 3, 3)


def engage(p_master, R_master, p_slave, R_slave) -> ClutchState:
    """Start following: the current handle pose maps to the current slave pose."""
    return ClutchState(False, *(np.array(a, dtype=float) for a in (p_master, R_master, p_slave, R_slave)))


def slave_command(m: Mapping, st: ClutchState, p_master, R_master) -> tuple[np.ndarray, np.ndarray]:
    """Slave position and orientation commanded by the handle pose (the held anchors while clutched): the
    handle's displacement since the anchor, scaled and registered (``R_slave_master``), moves the anchored
    slave position, and the handle's rotation since the anchor, expressed in the slave frame, turns the
    anchored tool. One pose ``(3,)``, ``(3, 3)`` or a stack ``(..., 3)``, ``(..., 3, 3)``. The law is
    :func:`affine_rows`, the loop's own (compiled), applied pose by pose."""
    if st.clutched:
        return st.p_slave_anchor, st.R_slave_anchor
    r = np.asarray(m.R_slave_master, dtype=float)
    # The position and the rotation each over their own batch (the position depends on no rotation but the
    # registration's, the rotation on no position), broadcast with the mapping's as numpy would.
    vectors = [np.asarray(a, dtype=float) for a in (p_master, st.p_master_anchor, st.p_slave_anchor)]
    rotations = [np.asarray(a, dtype=float) for a in (R_master, st.R_master_anchor, st.R_slave_anchor)]
    p_batch = np.broadcast_shapes(r.shape[:-2], *(v.shape[:-1] for v in vectors))
    R_batch = np.broadcast_shapes(r.shape[:-2], *(x.shape[:-2] for x in rotations))
    eye, zero = np.eye(3), np.zeros(3)
    r_p, r_R = np.broadcast_to(r, (*p_batch, 3, 3)), np.broadcast_to(r, (*R_batch, 3, 3))
    p_m, p_ma, p_sa = (np.broadcast_to(v, (*p_batch, 3)) for v in vectors)
    R_m, R_ma, R_sa = (np.broadcast_to(x, (*R_batch, 3, 3)) for x in rotations)
    p_out, R_out = np.empty((*p_batch, 3)), np.empty((*R_batch, 3, 3))
    for i in np.ndindex(*p_batch):
        p_out[i] = _command(r_p[i], m.motion_scale, (p_ma[i], eye, p_sa[i], eye), p_m[i], eye)[:3]
    for i in np.ndindex(*R_batch):
        R_out[i] = _command(r_R[i], m.motion_scale, (zero, R_ma[i], zero, R_sa[i]), zero, R_m[i])[6:].reshape(
            3, 3
        )
    return p_out, R_out


def _command(r, scale: float, anchors, p_master, R_master) -> np.ndarray:
    """:func:`affine_rows` of one pose under one registration ``r`` and anchors ``(p_m, R_m, p_s, R_s)``."""
    terms = affine_command(Mapping(r, motion_scale=scale), ClutchState(False, *anchors))
    return _affine_rows(affine_floats(terms), affine_pose(p_master, R_master), 0, 12)


class AffineCommand(NamedTuple):
    """:func:`slave_command` of one mapping and anchor set for one pose, as ``p = A p_master + b`` and
    ``R = R_slave_master R_master C``: three products per pose instead of six (the loop maps every sample)."""

    clutched: bool
    A: np.ndarray  # (3, 3) motion scale times the registration
    b: np.ndarray  # (3,) the held position while clutched
    C: np.ndarray  # (3, 3) R_master_anchor^T R_slave_master^T R_slave_anchor (clutched: the held rotation)
    R_slave_master: np.ndarray


def affine_command(m: Mapping, st: ClutchState) -> AffineCommand:
    """The terms of :func:`slave_command` that stay fixed until the next press, release or new mapping."""
    r = np.asarray(m.R_slave_master, dtype=float)
    if r.shape != (3, 3) or np.shape(st.p_master_anchor) != (3,):
        raise ValueError("affine_command maps one pose: shapes (3, 3) and (3,)")
    A = m.motion_scale * r
    if st.clutched:
        p_held, R_held = np.array(st.p_slave_anchor, dtype=float), np.array(st.R_slave_anchor, dtype=float)
        return AffineCommand(True, A, p_held, R_held, r)
    b = st.p_slave_anchor - A @ st.p_master_anchor
    C = st.R_master_anchor.T @ r.T @ st.R_slave_anchor
    return AffineCommand(False, A, b, C, r)


def apply_affine(terms: AffineCommand, p_master, R_master) -> tuple[np.ndarray, np.ndarray]:
    """``(p_slave, R_slave)`` of :func:`slave_command` from its :func:`affine_command` terms (in floats, by
    :func:`affine_rows`, as the loop maps every sample)."""
    out = _affine_rows(affine_floats(terms), affine_pose(p_master, R_master), 0, 12)
    return out[:3], out[6:].reshape(3, 3)


def affine_pose(p_master, R_master, v_master=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A handle pose and velocity in the layout :func:`affine_rows` reads at ``t = 0``, ``vel = 12``: the
    top three rows of ``T_base_handle`` row by row, then the velocity (the master arm's state array holds
    them so at its own offsets)."""
    p, R = np.asarray(p_master, dtype=float), np.asarray(R_master, dtype=float)
    v = np.asarray(v_master, dtype=float)
    if p.shape != (3,) or R.shape != (3, 3) or v.shape != (3,):
        raise ValueError(f"one pose: shapes (3,), (3, 3) and (3,), got {p.shape}, {R.shape} and {v.shape}")
    return np.concatenate([np.column_stack([R, p]).ravel(), v])


def affine_floats(terms: AffineCommand) -> np.ndarray:
    """The terms as :func:`affine_rows` takes them: ``(clutched, A, b, R_slave_master, C)``, 31 floats."""
    parts = [np.atleast_1d(float(terms.clutched))]
    parts += [np.asarray(a, dtype=float).ravel() for a in (terms.A, terms.b, terms.R_slave_master, terms.C)]
    k = np.concatenate(parts)
    if k.shape != (31,):
        raise ValueError("affine_floats maps one pose: A, R_slave_master and C (3, 3), b (3,)")
    return k


def affine_rows(k, x, t: int, vel: int) -> np.ndarray:
    """``(p (3), v (3), R (9, row by row))`` of the slave command for the handle pose in ``x[t:t + 12]``
    (the top three rows of ``T_base_handle``) and velocity ``x[vel:vel + 3]``, with the terms ``k`` of
    :func:`affine_floats`: ``p = A p_m + b``, ``v = A v_m`` (zero while clutched),
    ``R = (R_slave_master R_m) C``, each sum left to right. Floats only: the loop calls it compiled."""
    out = np.zeros(15)
    if k[0] != 0.0:  # clutched: the held pose, at rest
        for i in range(3):
            out[i] = k[10 + i]
        for i in range(9):
            out[6 + i] = k[22 + i]
        return out
    for i in range(3):
        a0, a1, a2 = k[1 + 3 * i], k[2 + 3 * i], k[3 + 3 * i]
        out[i] = (a0 * x[t + 3] + a1 * x[t + 7] + a2 * x[t + 11]) + k[10 + i]
        out[3 + i] = a0 * x[vel] + a1 * x[vel + 1] + a2 * x[vel + 2]
    for i in range(3):
        r0, r1, r2 = k[13 + 3 * i], k[14 + 3 * i], k[15 + 3 * i]
        m0 = r0 * x[t] + r1 * x[t + 4] + r2 * x[t + 8]
        m1 = r0 * x[t + 1] + r1 * x[t + 5] + r2 * x[t + 9]
        m2 = r0 * x[t + 2] + r1 * x[t + 6] + r2 * x[t + 10]
        for j in range(3):
            out[6 + 3 * i + j] = m0 * k[22 + j] + m1 * k[25 + j] + m2 * k[28 + j]
    return out


_affine_rows = kernel(affine_rows)


def press(m: Mapping, st: ClutchState, p_master, R_master) -> ClutchState:
    """Clutch pressed: freeze the command where the handle has it now."""
    if st.clutched:
        return st
    p, R = slave_command(m, st, p_master, R_master)
    return ClutchState(True, st.p_master_anchor, st.R_master_anchor, p, R)


def release(m: Mapping, st: ClutchState, p_master, R_master) -> ClutchState:
    """Clutch released: re-anchor at the current handle pose and the held command (no jump)."""
    if not st.clutched:
        return st
    return ClutchState(
        False,
        np.array(p_master, dtype=float),
        np.array(R_master, dtype=float),
        st.p_slave_anchor,
        st.R_slave_anchor,
    )


def velocity_to_slave(m: Mapping, v_master, clutched: bool = False) -> np.ndarray:
    """Slave velocity command for a handle velocity (zero while clutched)."""
    v = m.motion_scale * np.einsum("...ij,...j->...i", m.R_slave_master, np.asarray(v_master))
    return np.zeros_like(v) if clutched else v


def force_to_master(m: Mapping, f_slave, clutched: bool = False) -> np.ndarray:
    """Force to render at the handle for a slave-frame force: ``k_f R^T f`` (zero while clutched: the
    operator repositions the handle freely)."""
    f = m.k_force * np.einsum("...ji,...j->...i", m.R_slave_master, np.asarray(f_slave))
    return np.zeros_like(f) if clutched else f
