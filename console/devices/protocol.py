"""The device interface the loop drives: one Protocol per role, met alike by the simulated arms of this
package and by the devices behind a link (:mod:`console.link`); the loop tells them apart only through
``link_health()``, which linked devices add (:class:`Linked`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class MasterDevice(Protocol):
    """What the loop uses of a master (the handle in the master base frame; SI units)."""

    state: object  # MasterState(q_si, qd_si)
    T_base_handle: np.ndarray
    J_b: np.ndarray
    hand_force_base_n: np.ndarray
    saturated: np.ndarray

    @property
    def position_m(self) -> np.ndarray: ...
    @property
    def rotation(self) -> np.ndarray: ...
    def velocity_m_per_s(self) -> np.ndarray: ...
    def twist_body(self) -> np.ndarray: ...
    def mapping_floats(self) -> tuple[np.ndarray, int, int]: ...
    def step(self, target_p, target_R, force_base_n, roll_torque_nm: float, dt_s: float) -> None: ...


@runtime_checkable
class SlaveDevice(Protocol):
    """What the loop uses of a slave (the tool tip in the fulcrum frame; actuators t_p3, l1, l2, t_p6,
    t_s5, t_s6)."""

    target: np.ndarray
    setpoint: object  # SlaveJoints
    joints: object  # SlaveJoints
    T_measured: np.ndarray
    geometry: object

    def solve(self, T_setpoint: np.ndarray, gripper_m: float) -> str | None: ...
    def apply(self, actuators_setpoint) -> None: ...
    def step(self) -> None: ...
    def actuator_velocity(self) -> np.ndarray: ...
    def reset(self) -> None: ...
    @property
    def actuators_measured(self) -> list[float]: ...
    @property
    def actuators_setpoint(self) -> list[float]: ...


@runtime_checkable
class Linked(Protocol):
    """A device behind a link adds these; ``status`` is "ok" or "lost", ``kind`` "udp" or "itp"."""

    def link_health(self) -> dict: ...
    def close(self) -> None: ...


#: What builds the devices of a world: ``(role, dt_s, T_home, gripper_home_m) -> device`` with ``role``
#: "master" or "slave" (``T_home``, the slave's home tool pose in the fulcrum frame, and the gripper's home
#: opening are the slave's). The composition root chooses it; the world never imports a link.
DeviceFactory = Callable[[str, float, np.ndarray, float], object]
