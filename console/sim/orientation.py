"""Tool orientation relative to the shaft, and the wrist-tilt dead-band (pure math).

References: Cavusoglu 1997, section 3.1.1 (the 2-DOF pitch-roll wrist, singular when straight).
"""

from __future__ import annotations

import math

import numpy as np

from console.kinematics import se3

#: Registration of the master base frame (z up, stylus along -y) to the slave's fulcrum frame (z into the
#: patient), spatially consistent as the report asks, for the surgeon at the console facing the patient as
#: the scene places them: handle up moves the tool up (out of the patient), handle pushed away from the
#: surgeon moves the tool away, handle to the right moves it to the right.
R_FULCRUM_MASTER = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def shaft_rotation(p_tip: np.ndarray) -> np.ndarray:
    """The least rotation taking the fulcrum's z axis onto the tool shaft through ``p_tip`` (no twist).

    The tool's orientation is commanded relative to this frame: moving the tip then needs no wrist motion,
    which keeps the 2-DOF wrist away from the roll swings an absolute orientation would demand near its
    singular straight pose.
    """
    n = p_tip / np.linalg.norm(p_tip)
    axis = np.array([-n[1], n[0], 0.0])  # z x n
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.eye(3)
    angle = math.atan2(s, n[2])
    return se3.exp_so3(axis / s * angle)


#: Commanded wrist tilts below this are dropped (continuously): a 2-DOF pitch-roll wrist must roll to the
#: direction of any tilt first, so hand tremor of a fraction of a degree would make it swing through +-90 deg.
WRIST_TILT_DEADBAND_RAD = math.radians(3.0)


def wrist_deadband(R_rel: np.ndarray) -> np.ndarray:
    """Swing-twist split of a shaft-relative orientation, with the swing (tilt) shrunk by a dead-band."""
    twist = math.atan2(R_rel[1, 0] - R_rel[0, 1], R_rel[0, 0] + R_rel[1, 1])
    c, s = math.cos(twist), math.sin(twist)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    swing = R_rel @ Rz.T
    z = swing[:, 2]
    tilt = math.atan2(math.hypot(z[0], z[1]), z[2])
    if tilt <= WRIST_TILT_DEADBAND_RAD:
        return Rz
    axis = np.array([-z[1], z[0], 0.0]) / math.hypot(z[0], z[1])
    return se3.exp_so3(axis * (tilt - WRIST_TILT_DEADBAND_RAD)) @ Rz
