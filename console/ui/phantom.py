"""The predictive display's phantom: the slave drawn where the master commands it now, before any delay.

Under delay the operator's video is late (:mod:`console.ui.operator_view`) and so is the slave itself: it
follows the command one forward delay later. The phantom is the slave's kinematic model posed at the
master's undelayed command, the snapshot's ``master.mapped`` (the tip in the fulcrum frame and the tool's
orientation relative to the shaft, as it goes into the forward channel): the tool orientation is
:func:`~console.sim.orientation.tool_rotation` of it, as the slave computes it, and the bodies are the
links of the inverse kinematics of that tool pose. It is drawn, never simulated: it does not touch the
tissue model, and passes through the tissue where the command does.

The phantom's frame :data:`PHANTOM` sits at the fulcrum but outside the shared ``/fulcrum`` node that an
operator's browser shadows, so every browser sees it over what it shows: the lab view's live slave and an
operator's delayed site alike.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import viser

from console.kinematics import slave as slave_kin
from console.sim.orientation import tool_rotation
from console.ui import layout, models
from console.ui.frames import wxyz_position
from console.ui.ghost import STILL_BODIES, body_mesh
from console.ui.scene import PHANTOM, MovedPoses

#: A colour no other body of the scene has (the ghost is blue, the target green).
COLOR_PHANTOM = (200, 80, 230)
PHANTOM_OPACITY = 0.4
#: The line the GUI shows beside the toggle.
PHANTOM_NOTE = (
    "The phantom shows the command, not the tissue's response (none in the supervisory mode: "
    "the markers show the plan)."
)


def commanded_tool(snap: dict) -> np.ndarray | None:
    """``T_fulcrum_tool`` (4x4) the master commands in ``snap``, before the forward channel (None: the
    snapshot does not carry the mapped command, e.g. an older recording)."""
    mapped = snap.get("master", {}).get("mapped")
    if mapped is None:
        return None
    p = np.asarray(mapped["position_m"], dtype=float)
    T = np.eye(4)
    T[:3, :3] = tool_rotation(p, mapped["wxyz"])
    T[:3, 3] = p
    return T


class PredictivePhantom:
    """The phantom in the shared scene under :data:`~console.ui.scene.PHANTOM` (posed ``T_world_fulcrum``,
    its bodies ``T_fulcrum_body``); :meth:`update` with each published snapshot."""

    def __init__(self, server: viser.ViserServer, assets_dir: Path | None):
        self.model = models.slave_model(assets_dir)
        s = server.scene
        wxyz, position = wxyz_position(layout.T_WORLD_FULCRUM)
        self.frame = s.add_frame(PHANTOM, show_axes=False, visible=False, wxyz=wxyz, position=position)
        self.bodies = {
            name: s.add_mesh_simple(
                f"{PHANTOM}/{name}",
                *body_mesh(body),
                color=COLOR_PHANTOM,
                opacity=PHANTOM_OPACITY,
                cast_shadow=False,
                receive_shadow=False,
            )
            for name, body in self.model.bodies.items()
            if name not in STILL_BODIES
        }
        self._poses = MovedPoses(self.bodies)
        self._joints: slave_kin.SlaveJoints | None = None
        #: ``T_fulcrum_tool`` the phantom stands at (None: not drawn yet).
        self.T_fulcrum_tool: np.ndarray | None = None
        #: ``{body: T_fulcrum_body}`` it was last posed with.
        self.link_poses: dict[str, np.ndarray] = {}

    def update(self, snap: dict) -> None:
        """Shown while the live config's ``predictive_display`` is on, at the snapshot's command; hidden in
        the supervisory mode, where the master commands no motion (its frozen command would stand where the
        plan began: the waypoint markers show the plan instead)."""
        config = snap["config"]
        on = bool(config.get("predictive_display", False)) and config.get("mode") != "supervisory"
        T = commanded_tool(snap) if on else None
        self.frame.visible = T is not None
        if T is None:
            return
        opening = float(snap["slave"].get("gripper_opening_m", 0.0))
        try:
            self._joints = slave_kin.inverse_kinematics(T, gripper_opening_m=opening, previous=self._joints)
        except ValueError:
            return  # a command out of the workspace: keep the last drawable pose
        self.T_fulcrum_tool = T
        self.link_poses = {k: v for k, v in slave_kin.link_poses(self._joints).items() if k in self.bodies}
        self._poses.set(self.link_poses)
