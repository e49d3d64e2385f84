"""The 4-DOF laparoscope holder the reconstruction code poses its views with (report section 7.1).

The kinematics themselves are :mod:`console.kinematics.scope`: the loop moves the live camera arm with them,
and ``console.sim`` sits below ``console.vision`` in the layer order, so they cannot live here. This module
re-exports them for the vision code, whose default :class:`ScopeHolder` pivots about the instrument's own
fulcrum (the trocar frame is the fulcrum frame), as the synthetic pairs and the reconstruction API expect;
:data:`LIVE_SCOPE` is the workstation's arm beside it.
"""

from __future__ import annotations

from console.kinematics.scope import (
    LIVE_SCOPE,
    LIVE_SCOPE_HOME,
    ScopeHolder,
    ScopeJoints,
    in_view,
    rot_x,
    rot_y,
    rot_z,
)

__all__ = [
    "LIVE_SCOPE", "LIVE_SCOPE_HOME", "ScopeHolder", "ScopeJoints", "in_view", "rot_x", "rot_y", "rot_z",
]  # fmt: skip
