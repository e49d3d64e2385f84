"""Kinematics of the Berkeley/UCSF telesurgical workstation (Cavusoglu 1997, chapter 3).

- :mod:`console.kinematics.se3`: SE(3) helpers (twists ``(v, omega)``, exponentials, adjoint, quaternions).
- :mod:`console.kinematics.master`: master forward kinematics and body Jacobian, joint limits, link poses.
- :mod:`console.kinematics.slave`: slave inverse/forward kinematics, parallel-stage forward kinematics,
  geometry (``assets/slave_geometry.json``), link poses.
- :mod:`console.kinematics.limits`: the slave's limits and :class:`WorkspaceError`.
- :mod:`console.kinematics.scope`: the 4-DOF laparoscope holder about its own trocar (forward and inverse
  kinematics, limits, lens angle, field of view) and the live camera arm's placement.
- :mod:`console.kinematics.meshes`: link meshes (trimesh), written to ``assets/*.glb``.

Pure math: no viewer, threads or clocks. SI units, frames in pose names (``T_fulcrum_tool``).
"""

from console.kinematics import limits, master, se3, slave
from console.kinematics.limits import WorkspaceError

__all__ = ["WorkspaceError", "limits", "master", "se3", "slave"]
