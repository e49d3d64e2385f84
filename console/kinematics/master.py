"""Master manipulator: forward kinematics and body Jacobian of the 6-DOF stylus arm.

The master is an Immersion Impulse Engine 3000 (a 4-DOF joystick with 3 actuated axes: two gimbal rotations
m0, m1 and the shaft translation m2, plus the unactuated shaft twist m3) carrying two added joints m4, m5 and
a stylus handle. Joint m5 turns about the stylus' own axis (its axis passes through the handle point
``(0, -w, h)``), so it is the roll the operator uses to drive a needle; it is the one added DOF with a motor.

Base frame (the master's world): origin at the gimbal centre, z along the shaft at the zero configuration
(up, towards the operator's hand), x and y horizontal; the stylus points along -y at zero. Metres, radians.

References: Cavusoglu 1997, section 2 (device) and section 3.2, eqs. (3.38)-(3.42); the twists are the
verified reading of (3.38) (shared/design/KINEMATICS.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from console.kinematics.limits import WorkspaceError, check_finite

JOINT_NAMES = ("m0", "m1", "m2", "m3", "m4", "m5")

#: Joints with a motor: the Impulse Engine's gimbal m0, m1 and shaft m2 (forces in the translations) and the
#: stylus roll m5 (torque about the grasper axis). m3 and m4 are measured only.
ACTUATED_JOINTS = (0, 1, 2, 5)

#: (low, high) per joint, rad except m2 in m. The gimbal's +-0.45 rad at h = 0.17 m and the shaft's 15 cm
#: stroke give the Impulse Engine 3000's 6 x 6 x 6 inch workspace; m4 stops short of the wrist singularity
#: (m3 and m5 aligned at +-pi/2).
JOINT_LIMITS = (
    (-0.45, 0.45),
    (-0.45, 0.45),
    (-0.075, 0.075),
    (-math.pi / 2, math.pi / 2),
    (-1.2, 1.2),
    (-math.pi, math.pi),
)

#: Rigid bodies placed by :func:`link_poses`, base to tip.
LINK_NAMES = ("base", "yoke", "gimbal", "arm", "wrist", "fork", "stylus")


@dataclass(frozen=True)
class MasterGeometry:
    """Dimensions of the master (metres).

    ``h_m``: gimbal centre to wrist centre along the shaft with m2 = 0 (mid-stroke).
    ``w_m``: wrist centre to the stylus handle point, along the stylus axis.

    References: Cavusoglu 1997, eq. (3.39): ``g_m(0) = [I, (0, -w, h)]``.
    """

    h_m: float = 0.17
    w_m: float = 0.05

    def __post_init__(self):
        if not (math.isfinite(self.h_m) and math.isfinite(self.w_m) and self.h_m > 0 and self.w_m >= 0):
            raise ValueError(f"MasterGeometry needs h_m > 0 and w_m >= 0, got {self.h_m}, {self.w_m}")


DEFAULT_GEOMETRY = MasterGeometry()


def twists(geometry: MasterGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """``(6, 6)`` joint twists ``(v, omega)`` in the base frame at the zero configuration, rows m0..m5.

    References: Cavusoglu 1997, eq. (3.38) as read in KINEMATICS.md.
    """
    h = geometry.h_m
    return np.array(
        [
            [0, 0, 0, 0, -1, 0],
            [0, 0, 0, 1, 0, 0],
            [0, 0, 1, 0, 0, 0],
            [0, 0, 0, 0, 0, -1],
            [0, -h, 0, -1, 0, 0],
            [h, 0, 0, 0, -1, 0],
        ],
        dtype=float,
    )


def zero_pose(geometry: MasterGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """``g_m(0)``: the stylus frame at the zero configuration. References: Cavusoglu 1997, eq. (3.39)."""
    g0 = np.eye(4)
    g0[1, 3], g0[2, 3] = -geometry.w_m, geometry.h_m
    return g0


def _terms(s, c, q2, h, w):
    """Entries of the rotations and positions of the chain (floats or arrays alike), row-major.

    ``R01 = Ry(-q0) Rx(q1)`` is the gimbal, ``R345 = Rz(-q3) Rx(-q4) Ry(-q5)`` the wrist; the wrist centre is
    ``R01 (0, 0, h + q2)`` and the handle ``w`` from it along ``-R e_y``. Expanding the exponentials of
    (3.40) this way costs ~100 flops instead of six 4x4 products.
    """
    s0, s1, _, s3, s4, s5 = s
    c0, c1, _, c3, c4, c5 = c
    # R01 = [[c0, -s0 s1, -s0 c1], [0, c1, -s1], [s0, c0 s1, c0 c1]]
    a01, a02, a21, a22 = -s0 * s1, -s0 * c1, c0 * s1, c0 * c1
    s4s5, s4c5 = s4 * s5, s4 * c5
    b00, b01, b02 = c3 * c5 + s3 * s4s5, s3 * c4, s3 * s4c5 - c3 * s5
    b10, b11, b12 = c3 * s4s5 - s3 * c5, c3 * c4, s3 * s5 + c3 * s4c5
    b20, b21, b22 = c4 * s5, -s4, c4 * c5
    R = (
        c0 * b00 + a01 * b10 + a02 * b20, c0 * b01 + a01 * b11 + a02 * b21, c0 * b02 + a01 * b12 + a02 * b22,
        c1 * b10 - s1 * b20, c1 * b11 - s1 * b21, c1 * b12 - s1 * b22,
        s0 * b00 + a21 * b10 + a22 * b20, s0 * b01 + a21 * b11 + a22 * b21, s0 * b02 + a21 * b12 + a22 * b22,
    )  # fmt: skip
    hz = h + q2
    p = (a02 * hz - w * R[1], -s1 * hz - w * R[4], a22 * hz - w * R[7])
    a = (c0, a01, a02, 0.0, c1, -s1, s0, a21, a22)
    b = (b00, b01, b02, b10, b11, b12, b20, b21, b22)
    return a, b, R, p


def _jacobian_columns(b, R, p, c5, s5, w, zero=0.0):
    """Body-Jacobian columns (v, omega): ``omega_b = R^T omega_space``; ``v_b = omega_b x (R^T p)`` for the
    gimbal axes through the origin and ``w e_y x omega_b`` for the wrist axes through the wrist centre."""
    x = R[0] * p[0] + R[3] * p[1] + R[6] * p[2]
    y = R[1] * p[0] + R[4] * p[1] + R[7] * p[2]
    z = R[2] * p[0] + R[5] * p[1] + R[8] * p[2]
    o0x, o0y, o0z = -R[3], -R[4], -R[5]  # m0 about -y: R^T (-e_y)
    o1x, o1y, o1z = b[0], b[1], b[2]  # m1 about R0 e_x: R345^T e_x
    return (
        (o0y * z - o0z * y, o0z * x - o0x * z, o0x * y - o0y * x, o0x, o0y, o0z),
        (o1y * z - o1z * y, o1z * x - o1x * z, o1x * y - o1y * x, o1x, o1y, o1z),
        (b[6], b[7], b[8], zero, zero, zero),  # prismatic m2: v_b = R345^T e_z
        (-w * b[8], zero, w * b[6], -b[6], -b[7], -b[8]),  # m3 about -z: -R345^T e_z
        (w * s5, zero, w * c5, -c5, zero, s5),  # m4 about -x: -Ry(-q5)^T e_x
        (zero, zero, zero, zero, zero - 1.0, zero),  # m5 about -y, through the handle point
    )


def _scalar_joints(q) -> list[float] | None:
    """Joint list for the fast path (one configuration), or None for a batch."""
    if isinstance(q, np.ndarray):
        if q.ndim != 1:
            return None
        q = q.tolist()
    else:
        q = [float(x) for x in q]
    if len(q) != 6:
        raise ValueError(f"master joints: shape should be (*, 6), got {len(q)} values")
    if not math.isfinite(q[0] + q[1] + q[2] + q[3] + q[4] + q[5]):  # NaN/inf in any entry spoils the sum
        check_finite("master joints", q)
        raise ValueError(f"master joints out of range: {q!r}")
    return q


def _sincos(q):
    """Sines and cosines of the revolute joints (m2, prismatic, gets placeholders)."""
    sin, cos = math.sin, math.cos
    q0, q1, _, q3, q4, q5 = q
    return (sin(q0), sin(q1), 0.0, sin(q3), sin(q4), sin(q5)), (
        cos(q0),
        cos(q1),
        1.0,
        cos(q3),
        cos(q4),
        cos(q5),
    )


def _batch_terms(q, h, w):
    """Vectorized ``_terms`` on joint-major contiguous rows (much faster than strided columns)."""
    q = np.asarray(q, dtype=float)
    assert q.shape[-1:] == (6,), "master joints: shape should be (*, 6)"
    if not np.isfinite(q).all():
        raise ValueError("master joints must be finite")
    rows = np.ascontiguousarray(np.moveaxis(q, -1, 0))
    s, c = np.sin(rows), np.cos(rows)
    return q.shape[:-1], s, c, _terms(s, c, rows[2], h, w)


def _assemble(batch, entries, n_rows, n_cols):
    """Stack row-major ``entries`` (each scalar or batch-shaped) into a contiguous ``(*batch, n, m)``."""
    flat = np.empty((n_rows * n_cols, *batch))
    for k, e in enumerate(entries):
        flat[k] = e
    return np.ascontiguousarray(np.moveaxis(flat, 0, -1)).reshape(*batch, n_rows, n_cols)


def pose_matrix(R, p) -> np.ndarray:
    """``(4, 4)`` homogeneous transform from a row-major rotation (9 floats) and a position (3 floats)."""
    flat = [R[0], R[1], R[2], p[0], R[3], R[4], R[5], p[1], R[6], R[7], R[8], p[2], 0.0, 0.0, 0.0, 1.0]
    return np.array(flat).reshape(4, 4)


def jacobian_matrix(columns) -> np.ndarray:
    """``(6, 6)`` body Jacobian from its six columns (each ``(v, omega)``, 6 floats)."""
    j0, j1, j2, j3, j4, j5 = columns
    return np.array([v for i in range(6) for v in (j0[i], j1[i], j2[i], j3[i], j4[i], j5[i])]).reshape(6, 6)


def pose_and_jacobian_floats(q, geometry: MasterGeometry = DEFAULT_GEOMETRY) -> tuple[tuple, tuple, tuple]:
    """One configuration ``q`` (six floats) in Python floats: ``(R, p, columns)``.

    ``R`` is ``R_base_handle`` row-major (9 floats), ``p`` the handle position (3 floats) and ``columns`` the
    six columns of ``J_b`` (each ``(v, omega)``): the same numbers :func:`forward_kinematics_and_jacobian`
    returns as arrays, for a loop that computes on floats and would pay more for the arrays than for the
    kinematics.

    References: Cavusoglu 1997, eqs. (3.40)-(3.42).
    """
    if len(q) != 6:
        raise ValueError(f"master joints: shape should be (*, 6), got {len(q)} values")
    if not math.isfinite(q[0] + q[1] + q[2] + q[3] + q[4] + q[5]):
        _scalar_joints(q)  # raises, naming the offending entry
    w = geometry.w_m
    s, c = _sincos(q)
    _, b, R, p = _terms(s, c, q[2], geometry.h_m, w)
    return R, p, _jacobian_columns(b, R, p, c[5], s[5], w)


def forward_kinematics(q, geometry: MasterGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """``(*, 6) -> (*, 4, 4)``: ``T_base_stylus``, the product of exponentials (3.40) of m0..m5.

    One configuration runs on Python floats (a few microseconds); a batch runs vectorized in numpy.

    References: Cavusoglu 1997, eqs. (3.38)-(3.41).
    """
    h, w = geometry.h_m, geometry.w_m
    qs = _scalar_joints(q)
    if qs is not None:
        s, c = _sincos(qs)
        _, _, R, p = _terms(s, c, qs[2], h, w)
        return pose_matrix(R, p)
    batch, _, _, (_, _, R, p) = _batch_terms(q, h, w)
    return _assemble(batch, [*R[0:3], p[0], *R[3:6], p[1], *R[6:9], p[2], 0.0, 0.0, 0.0, 1.0], 4, 4)


def body_jacobian(q, geometry: MasterGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """``(*, 6) -> (*, 6, 6)``: body Jacobian ``J_b`` with ``T^-1 dT/dt = hat(J_b qdot)``, rows (v, omega).

    Column i is joint i's twist seen in the stylus frame, ``Ad_{T^-1} xi_i'`` with ``xi_i'`` the current
    space twist.

    References: Cavusoglu 1997, eq. (3.42) (unreadable in the scan; derived from the twists of (3.38)).
    """
    qs = _scalar_joints(q)
    if qs is None:
        return forward_kinematics_and_jacobian(q, geometry)[1]
    return jacobian_matrix(pose_and_jacobian_floats(qs, geometry)[2])


def forward_kinematics_and_jacobian(
    q, geometry: MasterGeometry = DEFAULT_GEOMETRY
) -> tuple[np.ndarray, np.ndarray]:
    """``(T_base_stylus, J_b)`` sharing the trigonometry: what a control loop needs each tick.

    References: Cavusoglu 1997, eqs. (3.40)-(3.42).
    """
    h, w = geometry.h_m, geometry.w_m
    qs = _scalar_joints(q)
    if qs is not None:
        R, p, columns = pose_and_jacobian_floats(qs, geometry)
        return pose_matrix(R, p), jacobian_matrix(columns)
    batch, s, c, (_, b, R, p) = _batch_terms(q, h, w)
    cols = _jacobian_columns(b, R, p, c[5], s[5], w)
    T = _assemble(batch, [*R[0:3], p[0], *R[3:6], p[1], *R[6:9], p[2], 0.0, 0.0, 0.0, 1.0], 4, 4)
    return T, _assemble(batch, [cols[j][i] for i in range(6) for j in range(6)], 6, 6)


def forward_kinematics_closed_form(q, geometry: MasterGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """``(*, 6) -> (*, 4, 4)``: the report's closed form (3.41), transcribed entry by entry (for tests).

    The scan lists the matrix column by column: entries 1-4 are column 1, 5-8 column 2, 9-12 column 3 and
    the last three the position.

    References: Cavusoglu 1997, eq. (3.41).
    """
    qb = np.asarray(q, dtype=float)
    assert qb.shape[-1:] == (6,), "master joints: shape should be (*, 6)"
    h, w, t2 = geometry.h_m, geometry.w_m, qb[..., 2]
    s0, s1, _, s3, s4, s5 = np.moveaxis(np.sin(qb), -1, 0)
    c0, c1, _, c3, c4, c5 = np.moveaxis(np.cos(qb), -1, 0)
    col1 = (
        c5 * (c0 * c3 + s0 * s1 * s3) + (-(c1 * c4 * s0) + (-(c3 * s0 * s1) + c0 * s3) * s4) * s5,
        -(c1 * c5 * s3) + (-(c4 * s1) + c1 * c3 * s4) * s5,
        c5 * (c3 * s0 - c0 * s1 * s3) + (c0 * c1 * c4 + (c0 * c3 * s1 + s0 * s3) * s4) * s5,
    )
    col2 = (
        c4 * (-(c3 * s0 * s1) + c0 * s3) + c1 * s0 * s4,
        c1 * c3 * c4 + s1 * s4,
        c4 * (c0 * c3 * s1 + s0 * s3) - c0 * c1 * s4,
    )
    col3 = (
        c5 * (-(c1 * c4 * s0) + (-(c3 * s0 * s1) + c0 * s3) * s4) - (c0 * c3 + s0 * s1 * s3) * s5,
        c5 * (-(c4 * s1) + c1 * c3 * s4) + c1 * s3 * s5,
        c5 * (c0 * c1 * c4 + (c0 * c3 * s1 + s0 * s3) * s4) - (c3 * s0 - c0 * s1 * s3) * s5,
    )
    pos = (
        -(h * c1 * s0) - t2 * c1 * s0 + w * c3 * c4 * s0 * s1 - w * c0 * c4 * s3 - w * c1 * s0 * s4,
        -(w * c1 * c3 * c4) - h * s1 - t2 * s1 - w * s1 * s4,
        h * c0 * c1 + t2 * c0 * c1 - w * c0 * c3 * c4 * s1 - w * c4 * s0 * s3 + w * c0 * c1 * s4,
    )
    out = np.zeros((*qb.shape[:-1], 4, 4))
    for j, col in enumerate((col1, col2, col3, pos)):
        for i in range(3):
            out[..., i, j] = col[i]
    out[..., 3, 3] = 1.0
    return out


def check_joint_limits(q) -> None:
    """Raise :class:`WorkspaceError` naming the first joint of ``q`` (``(6,)``) outside ``JOINT_LIMITS``."""
    qs = _scalar_joints(np.asarray(q, dtype=float).reshape(6))
    for name, value, (low, high) in zip(JOINT_NAMES, qs, JOINT_LIMITS, strict=True):
        if not low <= value <= high:
            unit = "m" if name == "m2" else "rad"
            raise WorkspaceError(f"{name}_{unit}", value, low, high)


def link_poses(q, geometry: MasterGeometry = DEFAULT_GEOMETRY) -> dict[str, np.ndarray]:
    """``{name: T_base_link}`` for every rigid body of the master at joints ``q`` (shape ``(6,)``).

    Each link frame is the product of the exponentials up to its joint times the link's zero pose: base,
    yoke (m0), gimbal (m1) at the gimbal centre; arm (m2) at the gimbal centre at m2 = 0, sliding along z;
    wrist (m3) and fork (m4) at the wrist centre; stylus (m5) at the handle point, equal to
    :func:`forward_kinematics`. Meshes in ``assets/master_links.glb`` are drawn in these frames.

    References: Cavusoglu 1997, eq. (3.40).
    """
    qs = _scalar_joints(np.asarray(q, dtype=float).reshape(6))
    s = [math.sin(x) for x in qs]
    c = [math.cos(x) for x in qs]
    a, _, R, p = _terms(s, c, qs[2], geometry.h_m, geometry.w_m)

    def pose(Rm, pos):
        T = np.eye(4)
        T[:3, :3] = Rm
        T[:3, 3] = pos
        return T

    R0 = np.array([[c[0], 0, -s[0]], [0, 1, 0], [s[0], 0, c[0]]])
    R01 = np.array(a).reshape(3, 3)
    R3 = np.array([[c[3], s[3], 0], [-s[3], c[3], 0], [0, 0, 1]])
    R4 = np.array([[1, 0, 0], [0, c[4], s[4]], [0, -s[4], c[4]]])
    centre = R01[:, 2] * (geometry.h_m + qs[2])
    return {
        "base": np.eye(4),
        "yoke": pose(R0, np.zeros(3)),
        "gimbal": pose(R01, np.zeros(3)),
        "arm": pose(R01, R01[:, 2] * qs[2]),
        "wrist": pose(R01 @ R3, centre),
        "fork": pose(R01 @ R3 @ R4, centre),
        "stylus": pose(np.array(R).reshape(3, 3), p),
    }
