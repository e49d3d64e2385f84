"""Tool orientation relative to the shaft, and the wrist-tilt dead-band (pure math).

References: Cavusoglu 1997, section 3.1.1 (the 2-DOF pitch-roll wrist, singular when straight).
"""

from __future__ import annotations

import math

import numpy as np

from console._jit import kernel
from console.kinematics import se3

Rows = tuple[tuple[float, float, float], ...]
_IDENTITY: Rows = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

#: Registration of the master base frame (z up, stylus along -y) to the slave's fulcrum frame (z into the
#: patient), spatially consistent as the report asks, for the surgeon at the console facing the patient as
#: the scene places them: handle up moves the tool up (out of the patient), handle pushed away from the
#: surgeon moves the tool away, handle to the right moves it to the right.
R_FULCRUM_MASTER = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: The master base frame (x to the surgeon's right, y away from them, z up) in the view frame of the image
#: they look at (x right, y down, z into the scene): with ``R_fulcrum_master = R_fulcrum_cam R_VIEW_MASTER``
#: the hand moves the tool as the camera shows it (:func:`console.teleop.mapping.registration`).
R_VIEW_MASTER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def shaft_rotation(p_tip: np.ndarray) -> np.ndarray:
    """The least rotation taking the fulcrum's z axis onto the tool shaft through ``p_tip`` (no twist).

    The tool's orientation is commanded relative to this frame: moving the tip then needs no wrist motion,
    which keeps the 2-DOF wrist away from the roll swings an absolute orientation would demand near its
    singular straight pose.
    """
    x, y, z = np.asarray(p_tip, dtype=float).tolist()
    return np.array(_shaft_rows(x, y, z))


def _shaft_rows(x: float, y: float, z: float) -> Rows:
    norm = math.sqrt(x * x + y * y + z * z)
    nx, ny, nz = x / norm, y / norm, z / norm
    s = math.sqrt(nx * nx + ny * ny)  # |z x n| (not hypot, whose compiled form rounds differently)
    if s < 1e-12:
        return _IDENTITY
    angle = math.atan2(s, nz) / s
    return _exp_rows(-ny * angle, nx * angle, 0.0)


#: Commanded wrist tilts below this are dropped (continuously): a 2-DOF pitch-roll wrist must roll to the
#: direction of any tilt first, so hand tremor of a fraction of a degree would make it swing through +-90 deg.
WRIST_TILT_DEADBAND_RAD = math.radians(3.0)


def wrist_deadband(R_rel: np.ndarray) -> np.ndarray:
    """Swing-twist split of a shaft-relative orientation, with the swing (tilt) shrunk by a dead-band."""
    return np.array(_deadband_rows(np.asarray(R_rel, dtype=float).tolist()))


def _deadband_rows(R_rel) -> Rows:
    (r00, r01, r02), (r10, r11, r12), (_, _, r22) = R_rel
    twist = math.atan2(r10 - r01, r00 + r11)
    c, s = math.cos(twist), math.sin(twist)
    Rz = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    # The swing R_rel Rz^T moves z as R_rel does: its z axis is R_rel's third column.
    zx, zy, zz = r02, r12, r22
    lateral = math.sqrt(zx * zx + zy * zy)
    tilt = math.atan2(lateral, zz)
    if tilt <= WRIST_TILT_DEADBAND_RAD:
        return Rz
    # Tilt axis z x z_tool (any horizontal axis for the tool turned right back, where it is undefined).
    ux, uy = (-zy / lateral, zx / lateral) if lateral > 0.0 else (1.0, 0.0)
    angle = tilt - WRIST_TILT_DEADBAND_RAD
    return _mul_compiled(_exp_rows(ux * angle, uy * angle, 0.0), Rz)


def tool_rotation(p_tip: np.ndarray, q_rel_wxyz) -> np.ndarray:
    """The commanded tool orientation in the fulcrum frame: ``shaft_rotation(p_tip) @ wrist_deadband(R_rel)``
    for the shaft-relative orientation ``R_rel`` of the quaternion ``q_rel_wxyz`` (w, x, y, z; any norm),
    in one compiled call (the loop runs it every tick)."""
    x, y, z = np.asarray(p_tip, dtype=float).tolist()
    w, qx, qy, qz = (float(v) for v in q_rel_wxyz)
    return _tool_rotation(x, y, z, w, qx, qy, qz)


def _quaternion_rows(w: float, x: float, y: float, z: float) -> Rows:
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return (
        (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
    )


def _mul(A: Rows, B: Rows) -> Rows:
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    r0, r1, r2 = A
    return (
        (r0[0] * b00 + r0[1] * b10 + r0[2] * b20, r0[0] * b01 + r0[1] * b11 + r0[2] * b21,
         r0[0] * b02 + r0[1] * b12 + r0[2] * b22),
        (r1[0] * b00 + r1[1] * b10 + r1[2] * b20, r1[0] * b01 + r1[1] * b11 + r1[2] * b21,
         r1[0] * b02 + r1[1] * b12 + r1[2] * b22),
        (r2[0] * b00 + r2[1] * b10 + r2[2] * b20, r2[0] * b01 + r2[1] * b11 + r2[2] * b21,
         r2[0] * b02 + r2[1] * b12 + r2[2] * b22),
    )  # fmt: skip


def _tool_rotation_floats(x: float, y: float, z: float, w: float, qx: float, qy: float, qz: float):
    """:func:`tool_rotation` on floats: a new 3x3 array."""
    rows = _mul_compiled(_shaft_compiled(x, y, z), _deadband_compiled(_quaternion_compiled(w, qx, qy, qz)))
    out = np.empty((3, 3))
    for i in range(3):
        out[i, 0], out[i, 1], out[i, 2] = rows[i]
    return out


# The helpers compiled (console._jit), each calling the compiled forms of the ones below it, so that the
# Python functions above and the kernel compute the same numbers.
_exp_rows = kernel(se3.exp_so3_rows)
_mul_compiled = kernel(_mul)
_quaternion_compiled = kernel(_quaternion_rows)
_shaft_compiled = kernel(_shaft_rows)
_deadband_compiled = kernel(_deadband_rows)
_tool_rotation = kernel(_tool_rotation_floats)
