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
from console.ui.view_hand import ViewHand

#: An operator's browser draws the delayed site under this root.
OPERATOR_ROOT = "/operator"
#: The scope's circular field of view, masked in an operator's browser.
MASK = f"{OPERATOR_ROOT}/scope_mask"
#: The operator's page shows the scope's whole circular field, this much wider than the circle's diameter
#: (across the page's height, or its width on a page taller than wide).
CIRCLE_MARGIN = 1.05
#: The circular mask (:func:`mask_ring`) sits this far in front of the lens (m): nearer than anything the
#: scope sees, beyond the operator's camera's near plane (:data:`OPERATOR_NEAR_M`).
MASK_DISTANCE_M = 0.004
OPERATOR_NEAR_M = 0.002
#: The browser camera's near plane outside the operator's view (viser's default).
LAB_NEAR_M = 0.01
#: The mask's outer edge, in radii of its hole: beyond the corners of any page the circle fits in.
MASK_OUTER_RADII = 12.0
MASK_SEGMENTS = 128
MASK_COLOR = (0, 0, 0)
#: Frames whose age error (:attr:`OperatorViews.age_error_s`) is kept.
AGE_ERRORS_KEPT = 4096


def scope_camera(
    snap: dict, aspect: float = 4.0 / 3.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """``(position, look_at, up, vertical fov rad)`` of the scope in the world at ``snap`` (None without a
    camera arm), for a page ``aspect`` (width / height) wide: OpenCV axes, looking along +z with -y up, as
    viser's cameras; the fov shows the whole circular field (``fov_deg`` is its diameter, as
    :func:`console.kinematics.scope.in_view` reads it) with :data:`CIRCLE_MARGIN`."""
    camera = snap.get("camera")
    if not camera:
        return None
    R, position = _world_cam(camera)
    tan_half = math.tan(math.radians(float(camera["fov_deg"])) / 2) * CIRCLE_MARGIN
    if aspect < 1.0:  # a page taller than wide: the circle fits its width
        tan_half /= aspect
    return position, position + 0.05 * R[:, 2], -R[:, 1], 2 * math.atan(tan_half)


def _world_cam(camera: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(R_world_cam, p_world_cam)`` of a snapshot's ``camera``."""
    R_fulcrum_cam = vtf.SO3(np.asarray(camera["pose"]["wxyz"], dtype=float)).as_matrix()
    R, p = layout.T_WORLD_FULCRUM[:3, :3], layout.T_WORLD_FULCRUM[:3, 3]
    return R @ R_fulcrum_cam, R @ np.asarray(camera["pose"]["position_m"], dtype=float) + p


def mask_ring(segments: int = MASK_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """The mask in its own frame (OpenCV camera axes): a flat ring at z = 1 around a hole of radius 1 (the
    field of view of half-angle 45 degrees), out to :data:`MASK_OUTER_RADII`. Scaled by
    ``(d tan(fov / 2), d tan(fov / 2), d)`` it is the field's edge ``d`` in front of the lens."""
    a = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    rim = np.stack([np.cos(a), np.sin(a), np.ones_like(a)], axis=1)
    outer = rim * (MASK_OUTER_RADII, MASK_OUTER_RADII, 1.0)
    vertices = np.concatenate([rim, outer]).astype(np.float32)
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = np.concatenate([np.stack([i, j, segments + i], 1), np.stack([j, segments + j, segments + i], 1)])
    return vertices, faces.astype(np.uint32)


def mask_scale(fov_deg: float) -> tuple[float, float, float]:
    """The scale of :func:`mask_ring` for a circular field of ``fov_deg`` (diameter)."""
    r = MASK_DISTANCE_M * math.tan(math.radians(float(fov_deg)) / 2)
    return (r, r, MASK_DISTANCE_M)


class OperatorView:
    """One browser's operator's view: the live site hidden, the delayed one drawn, the camera on the scope,
    and the scope's circular field of view masked (:data:`MASK`: a black ring just in front of the camera,
    posed where the camera is put, and where the browser reports its camera when it moves it)."""

    def __init__(self, client: viser.ClientHandle, draw: SceneFactory, gizmo=None):
        self.client = client
        self.shown_time_s: float | None = None  # loop time of the snapshot drawn last
        self.removed = False
        with client.atomic():
            self.hidden = hide_for(client, (FULCRUM,))
            self.scene = draw(client)
            self.mask = client.scene.add_mesh_simple(
                MASK, *mask_ring(), color=MASK_COLOR, side="double", cast_shadow=False, receive_shadow=False,
                visible=False,
            )  # fmt: skip
            client.camera.near = OPERATOR_NEAR_M
            #: The operator's hand in front of the scope (console.ui.view_hand), when there is a gizmo.
            self.hand = ViewHand(client, gizmo, OPERATOR_ROOT) if gizmo is not None else None
        self._camera: tuple | None = None
        self._fov_deg: float | None = None
        client.camera.on_update(self._follow_camera)

    def draw(self, snap: dict, live: dict | None = None) -> None:
        if self.hand is not None:
            self.hand.update(snap, live or snap)
        if snap["time_s"] == self.shown_time_s:
            return
        self.shown_time_s = float(snap["time_s"])
        with self.client.atomic():
            self.scene.update(snap)
            self._aim(snap)
        self.client.flush()

    def _aim(self, snap: dict) -> None:
        """The browser's camera on the scope, and the mask on the camera, sized to the field of view."""
        camera = snap.get("camera")
        self.mask.visible = camera is not None
        if camera is None:
            return
        fov_deg = float(camera["fov_deg"])
        if fov_deg != self._fov_deg:
            self._fov_deg = fov_deg
            self.mask.scale = mask_scale(fov_deg)
        pose = scope_camera(snap, _aspect(self.client.camera))
        if pose is None or _same(pose, self._camera):
            return
        self._camera = pose
        self._put(pose)
        R, p = _world_cam(camera)
        self.mask.wxyz, self.mask.position = vtf.SO3.from_matrix(R).wxyz, p

    def _put(self, pose: tuple) -> None:
        position, look_at, up, fov = pose
        browser = self.client.camera
        browser.up_direction = tuple(up)
        browser.position = tuple(position)
        browser.look_at = tuple(look_at)
        browser.fov = fov

    def _follow_camera(self, camera: viser.CameraHandle) -> None:
        """The browser reported its camera. Away from the scope (a drag or a zoom in the page): put back,
        since the operator's view is the scope's and nothing else; where it was put: the mask goes with it
        (it follows the camera where the browser reports it, to the frame)."""
        if self.removed:
            return
        put = self._camera
        if put is not None and not np.allclose(camera.position, put[0], atol=SCOPE_LOCK_M):
            self._put(put)
            return
        with self.client.atomic():
            self.mask.wxyz, self.mask.position = camera.wxyz, camera.position

    def remove(self) -> None:
        self.removed = True
        self.scene.remove()
        self.mask.remove()
        if self.hand is not None:
            self.hand.remove()
        for hidden in self.hidden:
            hidden.remove()
        self.client.camera.near = LAB_NEAR_M


#: A browser's camera this far from the scope's lens (m) was moved in the page: it is put back.
SCOPE_LOCK_M = 1e-4


def _aspect(camera: viser.CameraHandle) -> float:
    """The page's width over its height (4:3 until the browser has said)."""
    w, h = camera.image_width, camera.image_height
    return w / h if w > 0 and h > 0 else 4.0 / 3.0


def _same(a: tuple | None, b: tuple | None) -> bool:
    return a is not None and b is not None and all(np.allclose(x, y) for x, y in zip(a, b, strict=True))


class OperatorViews:
    """The browsers in the operator's view. :meth:`choose` switches one browser; :meth:`step` (the
    publisher, each frame) draws each one's delayed site."""

    def __init__(
        self,
        server: viser.ViserServer,
        draw: SceneFactory,
        gizmo=None,
        history: SnapshotHistory | None = None,
    ):
        self.server = server
        self.scene_factory = draw
        self.gizmo = gizmo
        #: The loop client's history when it keeps one (every published snapshot), else the frames' own.
        self._own_history = history is None
        self.history = SnapshotHistory() if history is None else history
        self.views: dict[int, OperatorView] = {}
        self.see_through = False  # the views' tissue translucent (an overlay under it is shown)
        #: Per frame drawn for an operator's browser: how much older than the video delay its snapshot is
        #: (s; ring buffer, benchmarks), and how many such frames there were.
        self.age_error_s = np.zeros(AGE_ERRORS_KEPT)
        self.frames = 0

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self.views.pop(client.client_id, None)

    def choose(self, client: viser.ClientHandle, operator: bool) -> None:
        """The operator's view for ``client`` (True) or the lab view again (False)."""
        view = self.views.pop(client.client_id, None)
        if view is not None:
            view.remove()
        if operator:
            view = self.views[client.client_id] = OperatorView(client, self.scene_factory, self.gizmo)
            view.scene.set_see_through(self.see_through)

    def set_see_through(self, on: bool) -> None:
        """Every operator's view draws the tissue translucent (True) or opaque."""
        self.see_through = bool(on)
        for view in list(self.views.values()):
            view.scene.set_see_through(on)

    def push(self, live: dict, lag_s: float = 0.0) -> dict | None:
        """Keep ``live`` in the history (unless the history is the loop client's, which keeps every snapshot
        the loop publishes, not only those a frame draws); the snapshot the operator's video shows now.
        ``lag_s``: how long ago the loop took ``live`` (its own clock ran on meanwhile), counted in the
        choice and in :attr:`age_error_s`."""
        if self._own_history:
            self.history.push(live)
        shown = seen(self.history, live, lag_s)
        if self.views and shown is not None:
            age_s = float(live["time_s"]) + lag_s - float(shown["time_s"])
            self.age_error_s[self.frames % len(self.age_error_s)] = age_s - video_delay_s(live)
            self.frames += 1
        return shown

    def draw(self, snap: dict | None, live: dict | None = None) -> None:
        """Each operator's browser its delayed site: ``snap``, from :meth:`push` (``live``: the snapshot a
        drag of the operator's hand starts from; ``snap`` if not given)."""
        if snap is None:
            return
        for client_id, view in list(self.views.items()):
            try:
                view.draw(snap, live)
            except Exception:  # a browser that just left: forget it, the others go on
                self.views.pop(client_id, None)

    def step(self, live: dict) -> None:
        """:meth:`push`, then :meth:`draw`."""
        self.draw(self.push(live), live)
