"""The device interface the loop drives, and the factories that build a device from its URL.

Two implementations of each role: the in-process models (``sim``: :class:`~console.sim.master_arm.MasterArm`
and :class:`~console.sim.slave_arm.SlaveArm`, the default) and devices behind a link (``udp://``, the
console's protocol; ``itp://``, the Raven II's). The linked ones subclass the models and replace only the
plant: the loop calls the same methods and reads the same attributes, and tells them apart only through
``link_health()``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from console.link.url import LinkUrl, parse_link_url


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


def _bind(url: LinkUrl) -> tuple[str, int] | None:
    if not url.bind_port:
        return None
    local = "127.0.0.1" if url.host in ("127.0.0.1", "localhost") else "0.0.0.0"
    return local, url.bind_port


def make_master(url: str, *, dt_s: float = 1e-3, T_home=None, gripper_home_m: float | None = None):
    """The master device for ``url`` (``T_home`` and ``gripper_home_m`` are the slave's: unused here)."""
    u = parse_link_url(url)
    if u.scheme == "sim":
        from console.sim.master_arm import MasterArm

        return MasterArm()
    if u.scheme == "udp":
        from console.link.udp_master import UdpMaster

        return UdpMaster(u.host, u.port, bind=_bind(u))
    from console.link.itp_master import ItpMaster

    return ItpMaster(u.host, u.port, dt_s=dt_s, arm=u.arm)


def make_slave(url: str, *, dt_s: float = 1e-3, T_home=None, gripper_home_m: float = 0.004):
    """The slave device for ``url``, homed at ``T_home`` (tool tip in the fulcrum frame)."""
    u = parse_link_url(url)
    if T_home is None:
        T_home = np.eye(4)
        T_home[:3, 3] = (0.0, 0.0, 0.10)
    if u.scheme == "sim":
        from console.sim.slave_arm import SlaveArm

        return SlaveArm(dt_s, T_home, gripper_home_m=gripper_home_m)
    if u.scheme == "udp":
        from console.link.udp_slave import UdpSlave

        return UdpSlave(
            u.host, u.port, dt_s=dt_s, T_home=T_home, gripper_home_m=gripper_home_m, bind=_bind(u)
        )
    from console.link.itp_slave import ItpSlave

    return ItpSlave(u.host, u.port, dt_s=dt_s, T_home=T_home, gripper_home_m=gripper_home_m, arm=u.arm,
                    bind=_bind(u), feedback=u.feedback)  # fmt: skip
