"""The arms of the workstation: the master and the slave (and later the camera arm), their state, their one
step each (compiled internals where it pays) and the device Protocol they share with devices behind a link.

Below :mod:`console.sim` (the world that drives them) and :mod:`console.link` (devices that speak a wire
protocol, built by composing this package's kinematics), above the math packages.
"""

from __future__ import annotations

import numpy as np

from console.devices.protocol import DeviceFactory, Linked, MasterDevice, SlaveDevice


def sim_devices(role: str, dt_s: float, T_home: np.ndarray, gripper_home_m: float):
    """The in-process models: the :data:`DeviceFactory` of a simulated workstation."""
    if role == "master":
        from console.devices.master_arm import MasterArm

        return MasterArm()
    from console.devices.slave_arm import SlaveArm

    return SlaveArm(dt_s, T_home, gripper_home_m=gripper_home_m)


__all__ = ["DeviceFactory", "Linked", "MasterDevice", "SlaveDevice", "sim_devices"]
