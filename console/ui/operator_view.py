"""The operator's view: one browser sees the site through the robot-held laparoscope, as late as its video.

A surgeon at a console sees the instrument and the tissue on a screen, through the scope, and under delay
that picture is late too: by the backward channel's delay plus the video's own latency
(``camera.video_latency_ms``). :class:`SnapshotHistory` keeps the publisher's recent snapshots (the loop's
own states, no second simulation), and :func:`seen` picks the one the video shows now. A browser that
chooses the operator's view (:class:`OperatorViews`) gets, in its own scene only, the slave and tissue of
that snapshot drawn under :data:`OPERATOR_ROOT`, the live ones hidden (a client-scoped invisible node
shadows the live ``/fulcrum``), and its camera locked to the scope's pose and field of view at that time.
Every other browser keeps the all-seeing lab view.
"""

from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as vtf

from console.sim.snapshot_history import HISTORY_S, SnapshotHistory, seen, video_delay_s  # noqa: F401 (moved)
from console.ui import layout
from console.ui.scene import FULCRUM, SceneFactory, hide_for

#: An operator's browser draws the delayed site under this root.
OPERATOR_ROOT = "/operator"
#: The scope's diagonal field of view over a 4:3 picture: the vertical one is 3/5 of the diagonal's tangent.
_VERTICAL_OF_DIAGONAL = 3.0 / 5.0


def scope_camera(snap: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """``(position, look_at, up, vertical fov rad)`` of the scope in the world at ``snap`` (None without a
    camera arm): OpenCV axes, looking along +z with -y up, as viser's cameras."""
    camera = snap.get("camera")
    if not camera:
        return None
    R_fulcrum_cam = vtf.SO3(np.asarray(camera["pose"]["wxyz"], dtype=float)).as_matrix()
    T = layout.T_WORLD_FULCRUM
    R = T[:3, :3] @ R_fulcrum_cam
    position = T[:3, :3] @ np.asarray(camera["pose"]["position_m"], dtype=float) + T[:3, 3]
    half = math.radians(float(camera["fov_deg"])) / 2
    fov = 2 * math.atan(math.tan(half) * _VERTICAL_OF_DIAGONAL)
    return position, position + 0.05 * R[:, 2], -R[:, 1], fov


class OperatorView:
    """One browser's operator's view: the live site hidden, the delayed one drawn, the camera on the scope."""

    def __init__(self, client: viser.ClientHandle, draw: SceneFactory):
        self.client = client
        self.shown_time_s: float | None = None  # loop time of the snapshot drawn last
        with client.atomic():
            self.hidden = hide_for(client, (FULCRUM,))
            self.scene = draw(client)
        self._camera: tuple | None = None

    def draw(self, snap: dict) -> None:
        if snap["time_s"] == self.shown_time_s:
            return
        self.shown_time_s = float(snap["time_s"])
        with self.client.atomic():
            self.scene.update(snap)
            pose = scope_camera(snap)
            if pose is not None and not _same(pose, self._camera):
                self._camera = pose
                position, look_at, up, fov = pose
                camera = self.client.camera
                camera.up_direction = tuple(up)
                camera.position = tuple(position)
                camera.look_at = tuple(look_at)
                camera.fov = fov
        self.client.flush()

    def remove(self) -> None:
        self.scene.remove()
        for hidden in self.hidden:
            hidden.remove()


def _same(a: tuple | None, b: tuple | None) -> bool:
    return a is not None and b is not None and all(np.allclose(x, y) for x, y in zip(a, b, strict=True))


class OperatorViews:
    """The browsers in the operator's view. :meth:`choose` switches one browser; :meth:`step` (the
    publisher, each frame) draws each one's delayed site."""

    def __init__(self, server: viser.ViserServer, draw: SceneFactory):
        self.server = server
        self.draw = draw
        self.history = SnapshotHistory()
        self.views: dict[int, OperatorView] = {}

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self.views.pop(client.client_id, None)

    def choose(self, client: viser.ClientHandle, operator: bool) -> None:
        """The operator's view for ``client`` (True) or the lab view again (False)."""
        view = self.views.pop(client.client_id, None)
        if view is not None:
            view.remove()
        if operator:
            self.views[client.client_id] = OperatorView(client, self.draw)

    def step(self, live: dict) -> None:
        self.history.push(live)
        if not self.views:
            return
        snap = seen(self.history, live)
        if snap is None:
            return
        for client_id, view in list(self.views.items()):
            try:
                view.draw(snap)
            except Exception:  # a browser that just left: forget it, the others go on
                self.views.pop(client_id, None)
