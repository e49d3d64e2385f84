"""The operator's hand in the operator's view: a gizmo in front of the scope, its arrows along the screen.

Through the scope the master's own gizmo (at the surgeon's console) is out of sight. In the operator's view
a browser drags a hand instead: a gizmo held at :data:`REST_CAM_M` in the camera frame of the picture shown,
its red arrow to the screen's right, green down, blue into the picture. A drag of it by ``dv`` (camera
frame, m) moves the master's handle target by ``R_VIEW_MASTER^T dv / s`` (``s`` the motion scale): the hand
moves in front of the screen as the gizmo does, so with the hand mapped in the scope's view
(``camera.mapping_frame = "scope"``) the tool moves with the gizmo, to the right on the screen for a drag to
the right. With the lab's fixed registration the same hand motion moves the tool as the lab frame says,
not as the screen shows: the lost association of visual and motor spaces the report describes (chapter 7).

Drags go through the console's :class:`~console.ui.handle.HandleGizmo`, so its rule holds here too: one
browser drives at a time. After a drag the gizmo goes back to its rest in front of the lens.
"""

from __future__ import annotations

import numpy as np
import viser
import viser.transforms as vtf

from console.sim.orientation import R_VIEW_MASTER
from console.ui import layout
from console.ui.handle import HandleGizmo

#: Where the hand rests in the camera frame (m): a little left of and below the middle (the panel covers the
#: right of the page), 60 mm ahead.
REST_CAM_M = np.array([-0.012, 0.010, 0.06])
#: Size of the gizmo's arrows (m): small, as it sits close to the lens.
SCALE_M = 0.02


def R_world_cam(camera: dict) -> np.ndarray:
    """The scope camera's orientation in the scene's world frame (OpenCV axes)."""
    R_fulcrum_cam = vtf.SO3(np.asarray(camera["pose"]["wxyz"], dtype=float)).as_matrix()
    return layout.T_WORLD_FULCRUM[:3, :3] @ R_fulcrum_cam


def rest_pose(camera: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(position, wxyz)`` of the resting hand in the scene's world frame, for the camera's pose."""
    T = layout.T_WORLD_FULCRUM
    R = R_world_cam(camera)
    lens = T[:3, :3] @ np.asarray(camera["pose"]["position_m"], dtype=float) + T[:3, 3]
    return lens + R @ REST_CAM_M, vtf.SO3.from_matrix(R).wxyz


def master_target(p_master_start_m, drag_world_m, R_world_cam_now: np.ndarray, scale: float) -> np.ndarray:
    """The handle target for a drag of the hand by ``drag_world_m`` (world frame) from its rest."""
    dv = R_world_cam_now.T @ np.asarray(drag_world_m, dtype=float)
    return np.asarray(p_master_start_m, dtype=float) + R_VIEW_MASTER.T @ dv / scale


class ViewHand:
    """One operator's-view browser's hand (see the module)."""

    def __init__(self, client: viser.ClientHandle, gizmo: HandleGizmo, root: str):
        self.client = client
        self.gizmo = gizmo
        self.controls = client.scene.add_transform_controls(
            f"{root}/hand", scale=SCALE_M, line_width=2.0, depth_test=False, opacity=0.9,
            disable_rotations=True,
        )  # fmt: skip
        self._rest: tuple[np.ndarray, np.ndarray] | None = None
        self._R: np.ndarray | None = None  # the camera's orientation the rest was drawn for
        #: While dragging: the rest the drag started from, the master target then and its wxyz, the scale.
        self._start: tuple[np.ndarray, np.ndarray, tuple, float] | None = None
        self._snap: dict | None = None
        self.controls.on_update(self._on_update)

    async def _on_update(self, event: viser.TransformControlsEvent) -> None:
        self.drag(event.phase, np.asarray(event.target.position, dtype=float))

    def drag(self, phase: str, position_world_m: np.ndarray) -> None:
        """A drag event at ``position_world_m``: the master target it stands for, through the gizmo's rule."""
        if self._start is None:
            if self._snap is None or self._rest is None or self._R is None:
                return
            target = self._snap["master"]["target"]
            p0 = np.asarray(target["position_m"], dtype=float)
            self._start = (
                self._rest[0].copy(),
                p0,
                tuple(target["wxyz"]),
                float(self._snap["config"]["scale"]),
            )
        rest, p0, wxyz, scale = self._start
        assert self._R is not None
        p = master_target(p0, position_world_m - rest, self._R, scale)
        self.gizmo.drag(phase if phase in ("start", "update", "end") else "update", self.client.client_id,
                        p, wxyz)  # fmt: skip
        if phase == "end":
            self._start = None
            self._place()

    def update(self, shown: dict, live: dict) -> None:
        """The hand at rest in front of the camera of the picture ``shown`` (unless it is being dragged);
        ``live``: the snapshot whose master target a drag starts from."""
        self._snap = live
        camera = shown.get("camera")
        if not camera:
            return
        self._rest = rest_pose(camera)
        self._R = R_world_cam(camera)
        if self._start is None:
            self._place()

    def _place(self) -> None:
        if self._rest is not None:
            self.controls.position = self._rest[0]
            self.controls.wxyz = self._rest[1]

    def remove(self) -> None:
        self.controls.remove()
