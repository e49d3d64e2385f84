"""The master's measured state, which every master device shares: joints, handle pose, body Jacobian, twist,
hand force and saturation flags, in the layout of :mod:`console.devices.master_kernel`'s state array.

The simulated arm (:class:`console.devices.master_arm.MasterArm`) adds the dynamics that advance it; a device
behind a link (:mod:`console.link`) assigns what its telemetry measured instead. Neither is the other: a
linked master has no simulated plant in it.

The state is one float array that each step (or assignment) replaces with a new one; the published arrays
(``state``, ``T_base_handle``, ``J_b``, ...) are read-only views of it, so they never change under a reader.
An assigned array is checked for its shape and copied into a new state, whose motion (twist, velocity) is
computed again.

References: Cavusoglu 1997, section 3.2 (master kinematics).
"""

from __future__ import annotations

import numpy as np

from console.devices import master_kernel as mk
from console.kinematics import master as master_kin
from console.kinematics.se3 import quat_floats
from console.plant.master import MasterState

#: Entries of ``J_b`` that are zero in every configuration (the float products leave them out).
_JACOBIAN_ZEROS = ((2, 3), (2, 4), (2, 5), (3, 1), (4, 1), (4, 4), (5, 0), (5, 1), (5, 2), (5, 3), (5, 5))
_ZEROS_ROWS, _ZEROS_COLS = (np.array(ix) for ix in zip(*((i, j) for j, i in _JACOBIAN_ZEROS), strict=True))


class MasterReading:
    """The measured state of a master at joints ``q0`` (default: the zero configuration), at rest."""

    def __init__(self, q0: np.ndarray | list[float] | None = None) -> None:
        geometry = master_kin.DEFAULT_GEOMETRY
        consts = np.zeros(mk.CONSTS_SIZE)
        consts[mk.H], consts[mk.W] = geometry.h_m, geometry.w_m
        self._consts = consts
        self._x = np.zeros(mk.STATE_SIZE)
        q = np.zeros(6) if q0 is None else np.asarray(q0, dtype=float)
        self.state = MasterState(q, np.zeros_like(q))
        master_kin.pose_and_jacobian_floats(self._x[mk.Q : mk.QD].tolist())  # raises for joints not finite
        mk.kinematics(self._x, consts)
        self._views: dict = {}

    def mapping_floats(self) -> tuple[np.ndarray, int, int]:
        """The handle pose and velocity as :func:`console.teleop.mapping.affine_rows` reads them: an array,
        the offset of ``T_base_handle``'s top three rows in it, and the offset of the base-frame velocity."""
        return self._x, mk.T, mk.VEL

    def _view(self, name: str, lo: int, hi: int, shape: tuple | None = None) -> np.ndarray:
        """A read-only view of the current state array, made once per state."""
        v = self._views.get(name)
        if v is None:
            v = self._x[lo:hi]
            if shape is not None:
                v = v.reshape(shape)
            v.flags.writeable = False
            self._views[name] = v
        return v

    def _assign(self, lo: int, hi: int, value, shape: tuple) -> None:
        """A new state array with ``value`` (checked for ``shape``) in ``[lo, hi)`` and the motion redone."""
        a = np.asarray(value, dtype=float)
        if a.shape != shape:
            raise ValueError(f"expected shape {shape}, got {a.shape}")
        x = self._x.copy()
        x[lo:hi] = a.ravel()
        mk.motion(x)
        self._x, self._views = x, {}

    @property
    def state(self) -> MasterState:
        s = self._views.get("state")
        if s is None:
            q, qd = self._view("q", mk.Q, mk.QD), self._view("qd", mk.QD, mk.T)
            s = self._views["state"] = MasterState(q, qd)
        return s

    @state.setter
    def state(self, value: MasterState) -> None:
        self._assign(mk.Q, mk.T, np.concatenate([np.ravel(value.q_si), np.ravel(value.qd_si)]), (12,))

    @property
    def T_base_handle(self) -> np.ndarray:
        return self._view("T", mk.T, mk.J, (4, 4))

    @T_base_handle.setter
    def T_base_handle(self, value: np.ndarray) -> None:
        self._assign(mk.T, mk.J, value, (4, 4))

    @property
    def J_b(self) -> np.ndarray:
        return self._view("J", mk.J, mk.TWIST, (6, 6))

    @J_b.setter
    def J_b(self, value: np.ndarray) -> None:
        J = np.asarray(value, dtype=float)
        if J.shape == (6, 6) and np.any(J[_ZEROS_ROWS, _ZEROS_COLS] != 0.0):
            raise ValueError("J_b of a MasterArm must be the master's body Jacobian (its zeros)")
        self._assign(mk.J, mk.TWIST, J, (6, 6))

    @property
    def saturated(self) -> np.ndarray:
        s = self._views.get("saturated")
        if s is None:
            s = self._views["saturated"] = self._x[mk.SATURATED : mk.LHS] != 0.0
        return s

    @saturated.setter
    def saturated(self, value: np.ndarray) -> None:
        self._assign(mk.SATURATED, mk.LHS, np.asarray(value, dtype=bool), (6,))

    @property
    def hand_force_base_n(self) -> np.ndarray:
        return self._view("f_hand", mk.F_HAND, mk.SATURATED)

    @hand_force_base_n.setter
    def hand_force_base_n(self, value: np.ndarray) -> None:
        self._assign(mk.F_HAND, mk.SATURATED, value, (3,))

    @property
    def position_m(self) -> np.ndarray:
        v = self._views.get("p")
        if v is None:
            v = self._views["p"] = self.T_base_handle[:3, 3]
        return v

    @property
    def rotation(self) -> np.ndarray:
        v = self._views.get("R")
        if v is None:
            v = self._views["R"] = self.T_base_handle[:3, :3]
        return v

    def record_floats(self) -> list[float]:
        """The record's master columns: joints (6), handle position (3) and orientation quaternion (4)."""
        v = self._views.get("record")
        if v is None:
            x = self._x[mk.Q : mk.QD].tolist()
            a, b, c, px, d, e, f, py, g, h, i, pz = self._x[mk.T : mk.T + 12].tolist()
            v = self._views["record"] = [*x, px, py, pz, *quat_floats(a, b, c, d, e, f, g, h, i)]
        return v

    def twist_body(self) -> np.ndarray:
        return self._x[mk.TWIST : mk.VEL].copy()

    def velocity_m_per_s(self) -> np.ndarray:
        """Handle linear velocity in the base frame."""
        return self._x[mk.VEL : mk.F_HAND].copy()
