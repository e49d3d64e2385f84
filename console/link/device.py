"""The device interface the loop drives, and the factories that build a device from its URL.

Two implementations of each role: the in-process models (``sim``:
:class:`~console.devices.master_arm.MasterArm` and :class:`~console.devices.slave_arm.SlaveArm`, the
default) and devices behind a link (``udp://``, the console's protocol; ``itp://``, the Raven II's). The
linked ones share the models' kinematic state (:class:`~console.devices.master_reading.MasterReading`,
:class:`~console.devices.slave_command.SlaveCommand`) but not their plants: the loop calls the same methods
and reads the same attributes (the Protocols of :mod:`console.devices.protocol`), and tells them apart only
through ``link_health()``. :func:`link_devices` is the device factory the composition root
(:func:`console.worlds.console_world`) hands a linked world.
"""

from __future__ import annotations

import numpy as np

from console.devices import sim_devices
from console.devices.protocol import Linked, MasterDevice, SlaveDevice
from console.link.url import LinkUrl, parse_link_url

__all__ = ["Linked", "MasterDevice", "SlaveDevice", "link_devices", "make_master", "make_slave"]


def _bind(url: LinkUrl) -> tuple[str, int] | None:
    if not url.bind_port:
        return None
    local = "127.0.0.1" if url.host in ("127.0.0.1", "localhost") else "0.0.0.0"
    return local, url.bind_port


def make_master(url: str, *, dt_s: float = 1e-3, T_home=None, gripper_home_m: float | None = None):
    """The master device for ``url`` (``T_home`` and ``gripper_home_m`` are the slave's: unused here)."""
    u = parse_link_url(url)
    if u.scheme == "sim":
        return sim_devices("master", dt_s, T_home, gripper_home_m or 0.0)  # the last two: the slave's
    if u.scheme == "udp":
        from console.link.udp_master import UdpMaster

        return UdpMaster(u.host, u.port, bind=_bind(u), key=u.key)
    from console.link.itp_master import ItpMaster

    return ItpMaster(u.host, u.port, dt_s=dt_s, arm=u.arm)


def make_slave(url: str, *, dt_s: float = 1e-3, T_home=None, gripper_home_m: float = 0.004):
    """The slave device for ``url``, homed at ``T_home`` (tool tip in the fulcrum frame)."""
    u = parse_link_url(url)
    if T_home is None:
        T_home = np.eye(4)
        T_home[:3, 3] = (0.0, 0.0, 0.10)
    if u.scheme == "sim":
        return sim_devices("slave", dt_s, T_home, gripper_home_m)
    if u.scheme == "udp":
        from console.link.udp_slave import UdpSlave

        return UdpSlave(
            u.host, u.port, dt_s=dt_s, T_home=T_home, gripper_home_m=gripper_home_m, bind=_bind(u), key=u.key
        )
    from console.link.itp_slave import ItpSlave

    return ItpSlave(u.host, u.port, dt_s=dt_s, T_home=T_home, gripper_home_m=gripper_home_m, arm=u.arm,
                    bind=_bind(u), feedback=u.feedback)  # fmt: skip


def link_devices(master_url: str, slave_url: str):
    """The :data:`~console.devices.DeviceFactory` of a workstation whose devices are at these URLs."""

    def build(role: str, dt_s: float, T_home: np.ndarray, gripper_home_m: float):
        if role == "master":
            return make_master(master_url, dt_s=dt_s)
        return make_slave(slave_url, dt_s=dt_s, T_home=T_home, gripper_home_m=gripper_home_m)

    return build
