"""ITP motion as increments: turn a pose stream into ``u_struct`` increments and back, without drift.

An ITP master sends each packet's change of the tool pose, not the pose (``u_struct``: position increments
in integer micrometres, an orientation increment as a unit quaternion that the slave pre-multiplies, a
grasp increment in milliradians that the slave subtracts; ``src/raven/local_io.cpp``, ``teleopIntoDS1``).
:class:`IncrementSender` keeps the pose it has sent so far as an integer, so rounding to micrometres never
accumulates; :class:`IncrementReceiver` integrates the increments as the slave does.

While disengaged (surgeon_mode 0, the Raven's pedal up) the slave ignores motion: the sender sends zero
increments and takes up the offset, so re-engaging continues from where the slave stood, without a jump.
"""

from __future__ import annotations

import numpy as np

from console.kinematics import se3
from console.kinematics.se3 import quat_wxyz
from console.link.itp import (
    GRASP_RAD_PER_M,
    MICRON_PER_M,
    MRAD_PER_RAD,
    SURGEON_DISENGAGED,
    SURGEON_ENGAGED,
    UStruct,
)


def _normalised(R: np.ndarray) -> np.ndarray:
    q = np.array(quat_wxyz(R))
    return se3.quaternion_wxyz_to_matrix(q / np.linalg.norm(q))


class IncrementSender:
    """The master side: pose in, increments out (positions in the sender's frame, m; gripper opening, m)."""

    def __init__(self, p0_m, R0, opening0_m: float = 0.0):
        self.sent_um = np.rint(np.asarray(p0_m, dtype=float) * MICRON_PER_M).astype(np.int64)
        self.R = np.array(R0, dtype=float)
        self.sent_mrad = round(opening0_m * GRASP_RAD_PER_M * MRAD_PER_RAD)
        self._off_p = np.zeros(3)
        self._off_R = np.eye(3)
        self._off_mrad = 0

    @property
    def position_m(self) -> np.ndarray:
        """Where the slave was told to be (the sender's frame): the sum of all increments sent."""
        return self.sent_um * (1.0 / MICRON_PER_M)

    def fill(self, u: UStruct, arm: int, p_m, R, opening_m: float, engaged: bool) -> None:
        """Write this packet's increments for ``arm`` toward the pose ``(p_m, R)`` into ``u``."""
        p_m = np.asarray(p_m, dtype=float)
        mrad = round(opening_m * GRASP_RAD_PER_M * MRAD_PER_RAD)
        if not engaged:
            self._off_p = self.position_m - p_m
            self._off_R = R.T @ self.R
            self._off_mrad = self.sent_mrad - mrad
            u.delx[arm] = u.dely[arm] = u.delz[arm] = u.grasp[arm] = 0
            u.Qx[arm], u.Qy[arm], u.Qz[arm], u.Qw[arm] = 0.0, 0.0, 0.0, 1.0
            u.surgeon_mode = SURGEON_DISENGAGED
            return
        want = np.rint((p_m + self._off_p) * MICRON_PER_M).astype(np.int64)
        d = want - self.sent_um
        self.sent_um = want
        u.delx[arm], u.dely[arm], u.delz[arm] = (int(v) for v in d)
        R_want = R @ self._off_R
        w, x, y, z = quat_wxyz(R_want @ self.R.T)
        self.R = R_want
        u.Qx[arm], u.Qy[arm], u.Qz[arm], u.Qw[arm] = x, y, z, w
        want_mrad = mrad + self._off_mrad
        u.grasp[arm] = self.sent_mrad - want_mrad  # the slave subtracts: a closing gripper sends positive
        self.sent_mrad = want_mrad
        u.surgeon_mode = SURGEON_ENGAGED


class IncrementReceiver:
    """The slave side: increments in, pose out (the receiver's frame)."""

    def __init__(self, p0_m, R0, opening0_m: float = 0.0):
        self.um = np.rint(np.asarray(p0_m, dtype=float) * MICRON_PER_M).astype(np.int64)
        self.R = np.array(R0, dtype=float)
        self.mrad = round(opening0_m * GRASP_RAD_PER_M * MRAD_PER_RAD)

    @property
    def position_m(self) -> np.ndarray:
        return self.um * (1.0 / MICRON_PER_M)

    @property
    def opening_m(self) -> float:
        return self.mrad / (GRASP_RAD_PER_M * MRAD_PER_RAD)

    def apply(self, u: UStruct, arm: int) -> bool:
        """Integrate one packet (only while engaged, as the Raven does); True if it moved."""
        if u.surgeon_mode != SURGEON_ENGAGED:
            return False
        self.um += np.array([u.delx[arm], u.dely[arm], u.delz[arm]], dtype=np.int64)
        x, y, z, w = u.quaternion_xyzw(arm)
        n = (w * w + x * x + y * y + z * z) ** 0.5
        if 0.5 < n < 2.0:  # a zero or absurd quaternion is no rotation, not a reflection
            self.R = _normalised(se3.quaternion_wxyz_to_matrix(np.array([w, x, y, z]) / n) @ self.R)
        self.mrad -= u.grasp[arm]
        return True
