"""The 3D scene: the room, both machines posed from snapshots, tissue, safety shell, force arrows, surfaces.

Scene tree (names carry the frame their children are expressed in)::

    /room/...                     patient, table, console desk (world)
    /fulcrum                      T_world_fulcrum: slave bodies, tissue, shell, contact-force arrow
    /fulcrum/scope                the camera arm: its trocar ring, and the scope's shaft posed at the lens
    /master_base                  T_world_master_base: master bodies, displayed-force arrow, hand offset
    /predictive_phantom           T_world_fulcrum: the slave at the master's undelayed command
    /plan_waypoints               T_world_fulcrum: a supervisory plan's picked waypoints
    /surfaces/<name>              reconstructed surfaces, each at its own T_world_mesh
    /replay/fulcrum, ...          a recording replayed in one browser (that browser's scene only)

Everything that moves is updated in :meth:`SceneView.update`, called by the publisher inside one
``server.atomic()`` block per frame; viser skips setters whose value did not change.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np
import trimesh
import viser
import viser.transforms as vtf

from console.kinematics.scope import LIVE_SCOPE, ScopeJoints
from console.ui import layout, models, tissue
from console.ui.frames import wxyz_position

FULCRUM = "/fulcrum"
MASTER_BASE = "/master_base"
#: The predictive display's phantom (:mod:`console.ui.phantom`) and a plan's waypoint markers
#: (:mod:`console.ui.supervisory_panel`): frames at the fulcrum, outside :data:`FULCRUM` so that a browser in
#: the operator's view, which shadows the live fulcrum, still sees them over its delayed site.
PHANTOM = "/predictive_phantom"
WAYPOINTS = "/plan_waypoints"
#: The label that names the operating state, above the room.
MODE_LABEL = "/room/mode"
#: A body pose that changed less than this (m, or quaternion components) is not re-sent.
POSE_TOL = 1e-5
#: The drawn laparoscope: a 10 mm scope, its rigid shaft this long from the lens back out of the body.
SCOPE_RADIUS_M = 0.005
SCOPE_LENGTH_M = 0.30
#: The scope's camera head (x, y, z along the shaft; m), drawn on the shaft's outer end.
SCOPE_HEAD_M = (0.028, 0.028, 0.05)


def _arrow_points(at: np.ndarray, force_n: np.ndarray) -> np.ndarray:
    """The arrow of ``force_n`` acting at ``at``, drawn :data:`layout.FORCE_ARROW_OFFSET_M` to the side of it
    (across the force, level where it can be): a force along the tool shaft would otherwise sit inside the
    shaft, unseen."""
    start = at + layout.FORCE_ARROW_OFFSET_M * _across(force_n)
    return np.stack([start, start + layout.FORCE_ARROW_M_PER_N * force_n])[None].astype(np.float32)


def _across(force_n: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to ``force_n``, horizontal unless the force is vertical."""
    side = np.cross(force_n, (0.0, 0.0, 1.0))
    if np.linalg.norm(side) < 1e-9 * max(float(np.linalg.norm(force_n)), 1e-300):
        side = np.cross(force_n, (1.0, 0.0, 0.0))
    norm = float(np.linalg.norm(side))
    return side / norm if norm > 0 else np.array([1.0, 0.0, 0.0])


class MovedPoses:
    """Poses bodies (``handles`` by name) from ``{name: T_parent_body}``, sending only those that moved by
    more than :data:`POSE_TOL`: one vectorized conversion and comparison per call, because each viser
    setter costs ~0.1 ms even when it finds nothing changed."""

    def __init__(self, handles: Mapping[str, viser.SceneNodeHandle]):
        self.handles = handles
        self._last: tuple[list[str], np.ndarray] | None = None

    def set(self, poses: dict[str, np.ndarray]) -> None:
        if not poses:
            return
        names = list(poses)
        T = np.stack([poses[n] for n in names])
        state = np.concatenate([vtf.SO3.from_matrix(T[:, :3, :3]).wxyz, T[:, :3, 3]], axis=1)
        last = self._last
        if last is None or last[0] != names:
            moved = np.ones(len(names), dtype=bool)
        else:
            moved = np.abs(state - last[1]).max(axis=1) > POSE_TOL
        for i in np.flatnonzero(moved):
            handle = self.handles[names[i]]
            handle.wxyz = state[i, :4]
            handle.position = state[i, 4:]
        self._last = (names, state)


class SceneView:
    """The scene of one session, drawn from its snapshots.

    ``server`` is the :class:`viser.ViserServer` (every browser sees the scene) or one browser's
    :class:`viser.ClientHandle` (only that browser does: a replay). ``root`` prefixes the machines' frames
    (``""``: :data:`FULCRUM` and :data:`MASTER_BASE` as they are; ``"/replay"``: ``/replay/fulcrum`` ...) so
    a second drawing can sit beside the live one; ``room=False`` leaves out what is drawn once for everyone
    (room, lights, up direction, initial camera) and puts the mode label under ``root``.
    """

    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        assets_dir: Path | None,
        *,
        shadows: bool = False,
        root: str = "",
        room: bool = True,
    ):
        if root and (not root.startswith("/") or root.endswith("/")):
            raise ValueError(f"a scene root is empty or '/name' without a trailing slash, got {root!r}")
        self._server = server
        self._scene = server.scene
        self.fulcrum = f"{root}{FULCRUM}"
        self.master_base = f"{root}{MASTER_BASE}"
        self._shadows = shadows
        if room:
            # Shadow maps cost every browser a render pass per light per frame: off unless asked for.
            self._scene.configure_default_lights(cast_shadow=shadows)
        self.master = models.master_model(assets_dir)
        self.slave = models.slave_model(assets_dir)
        if room:
            self._add_room()
        self._add_frames()
        self._add_scope()
        self._bodies = {
            robot.name: self._add_bodies(frame, robot)
            for frame, robot in ((self.fulcrum, self.slave), (self.master_base, self.master))
        }
        self._posers = {name: MovedPoses(handles) for name, handles in self._bodies.items()}
        self._tissue_key: tuple | None = None
        self._tissue_mesh = None
        self._shell = None
        self.see_through = False  # the tissue drawn translucent (an overlay under it is shown)
        s = self._scene
        zero = np.zeros((1, 2, 3), dtype=np.float32)
        arrow = {
            "shaft_radius": layout.FORCE_ARROW_SHAFT_M,
            "head_radius": layout.FORCE_ARROW_HEAD_M,
            "head_length": 2 * layout.FORCE_ARROW_HEAD_M,
        }
        self.force_env = s.add_arrows(
            f"{self.fulcrum}/force_environment", zero, layout.COLOR_FORCE_ENV, visible=False, **arrow
        )
        self.force_feedback = s.add_arrows(
            f"{self.master_base}/force_feedback", zero, layout.COLOR_FORCE_FEEDBACK, visible=False, **arrow
        )
        # Each arrow's magnitude at its head: the scale the arrow's length alone does not give.
        self.force_env_label = s.add_label(f"{self.fulcrum}/force_environment_label", "", visible=False)
        self.force_feedback_label = s.add_label(f"{self.master_base}/force_feedback_label", "", visible=False)
        self.hand_offset = s.add_line_segments(
            f"{self.master_base}/hand_offset",
            zero,
            layout.COLOR_TARGET,
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        self.mode_label = s.add_label(
            MODE_LABEL if room else f"{root}/mode", "", position=(-0.02, 0.0, 1.45), anchor="bottom-center",
            font_screen_scale=1.4,
        )  # fmt: skip
        self.surfaces: dict[str, viser.SceneNodeHandle] = {}

    # building ---------------------------------------------------------------------------------------
    def _add_room(self) -> None:
        s = self._scene
        s.set_up_direction("+z")
        if isinstance(self._server, viser.ViserServer):  # a browser's own camera is that browser's
            self._server.initial_camera.position = layout.CAMERA_POSITION
            self._server.initial_camera.look_at = layout.CAMERA_LOOK_AT
        # Without shadows the floor's shadow-catching plane and the boxes' shadow passes draw nothing but
        # still cost a software-rendering browser most of its frame rate (4.8 -> 9.2 frames/s measured).
        shadow = self._shadows
        s.add_grid("/room/floor", width=3.0, height=3.0, cell_size=0.25, section_size=1.0,
                   shadow_opacity=0.125 if shadow else 0.0)  # fmt: skip
        for name, size, center, color, opacity in (
            ("table", layout.TABLE_SIZE_M, layout.TABLE_CENTER_WORLD, layout.COLOR_TABLE, None),
            ("patient", layout.PATIENT_SIZE_M, layout.PATIENT_CENTER_WORLD, layout.COLOR_PATIENT, 0.22),
            ("console", layout.CONSOLE_SIZE_M, layout.CONSOLE_CENTER_WORLD, layout.COLOR_TABLE, None),
        ):
            s.add_box(f"/room/{name}", dimensions=size, color=color, position=center, opacity=opacity,
                      cast_shadow=shadow, receive_shadow=shadow)  # fmt: skip
        s.add_label("/room/slave_label", "slave", position=(0.30, 0.19, 1.05))
        s.add_label("/room/master_label", "master", position=(-0.35, 0.19, 1.05))

    def _add_frames(self) -> None:
        """The machines' base frames, and the trocar the slave's tool passes through."""
        s = self._scene
        frames = ((self.fulcrum, layout.T_WORLD_FULCRUM), (self.master_base, layout.T_WORLD_MASTER_BASE))
        self._frames: dict[str, viser.SceneNodeHandle] = {}
        for frame, T in frames:
            wxyz, p = wxyz_position(T)
            self._frames[frame] = s.add_frame(
                frame, wxyz=wxyz, position=p, axes_length=0.04, axes_radius=0.0015
            )
        # The trocar: a short ring around the fulcrum, in the abdominal wall.
        ring = trimesh.creation.annulus(r_min=0.007, r_max=0.014, height=0.012)
        s.add_mesh_simple(
            f"{self.fulcrum}/trocar",
            np.asarray(ring.vertices, np.float32),
            np.asarray(ring.faces, np.uint32),
            color=layout.COLOR_TROCAR,
            cast_shadow=self._shadows,
            receive_shadow=self._shadows,
        )
        s.add_label(f"{self.fulcrum}/trocar_label", "trocar (fulcrum)", position=(0.03, 0.0, -0.01))

    def _add_scope(self) -> None:
        """The camera arm: a ring for the scope's own trocar beside the instrument's, and the scope's shaft
        (a cylinder ending at the lens, sliding through that trocar, its camera head on the outer end),
        posed in :meth:`_update_scope`."""
        s = self._scene
        shadow = {"cast_shadow": self._shadows, "receive_shadow": self._shadows}
        self.scope = s.add_frame(f"{self.fulcrum}/scope", show_axes=False, visible=False)
        wxyz, p = wxyz_position(LIVE_SCOPE.T_fulcrum_trocar)
        ring = trimesh.creation.annulus(r_min=0.0065, r_max=0.012, height=0.010)
        s.add_mesh_simple(f"{self.fulcrum}/scope/trocar", np.asarray(ring.vertices, np.float32),
                          np.asarray(ring.faces, np.uint32), color=layout.COLOR_TROCAR, wxyz=wxyz, position=p,
                          **shadow)  # fmt: skip
        shaft = trimesh.creation.cylinder(radius=SCOPE_RADIUS_M, height=SCOPE_LENGTH_M, sections=24)
        shaft.apply_translation((0.0, 0.0, -0.5 * SCOPE_LENGTH_M))  # from the lens back along -z
        # The camera head on the shaft's outer end, where the holder grips the scope.
        head = trimesh.creation.box(extents=SCOPE_HEAD_M)
        head.apply_translation((0.0, 0.0, -SCOPE_LENGTH_M - 0.5 * SCOPE_HEAD_M[2]))
        shaft = trimesh.util.concatenate([shaft, head])
        self.scope_shaft = s.add_mesh_simple(
            f"{self.fulcrum}/scope/shaft", np.asarray(shaft.vertices, np.float32),
            np.asarray(shaft.faces, np.uint32), color=layout.COLOR_SCOPE, **shadow,
        )  # fmt: skip
        self._scope_joints: tuple | None = None

    def _add_bodies(self, frame: str, robot: models.RobotModel) -> dict[str, viser.SceneNodeHandle]:
        handles = {}
        shadow = {"cast_shadow": self._shadows, "receive_shadow": self._shadows}
        for name, body in robot.bodies.items():
            path = f"{frame}/{robot.name}/{name}"
            if body.glb is not None:
                handles[name] = self._scene.add_glb(path, body.glb, **shadow)
            else:
                handles[name] = self._scene.add_mesh_simple(
                    path, body.vertices, body.faces, color=body.color, **shadow
                )
        return handles

    # per frame --------------------------------------------------------------------------------------
    def update(self, snap: dict) -> None:
        for robot in (self.slave, self.master):
            self._posers[robot.name].set(robot.poses(snap))
            if robot.scales is not None:
                handles = self._bodies[robot.name]
                for name, scale in robot.scales(snap).items():
                    handles[name].scale = scale
        self._update_tissue(snap)
        self._update_forces(snap)
        self._update_scope(snap.get("camera"))
        self.mode_label.text = mode_text(snap["mode"])

    def _update_scope(self, camera: dict | None) -> None:
        """Pose the scope's shaft from the camera arm's joints (hidden for a snapshot without a camera, as
        an older recording's)."""
        self.scope.visible = camera is not None
        if camera is None:
            return
        joints = tuple(camera["joints"].values())
        if joints == self._scope_joints:
            return
        self._scope_joints = joints
        wxyz, p = wxyz_position(LIVE_SCOPE.T_fulcrum_shaft(ScopeJoints(**camera["joints"])))
        self.scope_shaft.wxyz, self.scope_shaft.position = wxyz, p

    def _update_tissue(self, snap: dict) -> None:
        key, build = tissue.current(snap)
        if key != self._tissue_key:
            self._tissue_key = key
            self._rebuild_tissue(build())
        if self._shell is None:
            return
        safety = snap["safety"]
        margin = float(safety.get("margin_m") or layout.DEFAULT_SAFETY_MARGIN_M)
        if margin != self._shell_margin:
            self._shell_margin = margin
            self._shell.vertices = self.tissue_patch.offset(margin)
        self._shell.visible = bool(safety["enabled"])
        self._shell.color = layout.COLOR_SHELL_ACTIVE if safety["active"] else layout.COLOR_SHELL_IDLE

    def set_see_through(self, on: bool) -> None:
        """Draw the tissue translucent (True), so that what an overlay shows under it is seen, or opaque."""
        self.see_through = bool(on)
        if self._tissue_mesh is not None:
            self._tissue_mesh.opacity = layout.TISSUE_SEE_THROUGH_OPACITY if on else None

    def _rebuild_tissue(self, patch: tissue.Patch | None) -> None:
        for handle in (self._tissue_mesh, self._shell):
            if handle is not None:
                handle.remove()
        self._tissue_mesh = self._shell = None
        self.tissue_patch = patch
        if patch is None:
            return
        self._tissue_mesh = self._scene.add_mesh_simple(
            f"{self.fulcrum}/tissue", patch.vertices, patch.faces, color=layout.COLOR_TISSUE, side="double",
            cast_shadow=self._shadows, receive_shadow=self._shadows,
            opacity=layout.TISSUE_SEE_THROUGH_OPACITY if self.see_through else None,
        )  # fmt: skip
        self._shell_margin = layout.DEFAULT_SAFETY_MARGIN_M
        self._shell = self._scene.add_mesh_simple(
            f"{self.fulcrum}/safety_shell",
            patch.offset(self._shell_margin),
            patch.faces,
            color=layout.COLOR_SHELL_IDLE,
            opacity=0.3,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    @staticmethod
    def _show_force(arrow, label, at: np.ndarray, force_n: np.ndarray, what: str) -> None:
        magnitude = float(np.linalg.norm(force_n))
        shown = magnitude > layout.FORCE_ARROW_MIN_N
        arrow.visible = label.visible = shown
        if shown:
            points = _arrow_points(at, force_n)
            arrow.points = points
            label.position = points[0, 1]
            label.text = f"{magnitude:.2f} N {what}"

    def _update_forces(self, snap: dict) -> None:
        tip = np.asarray(snap["slave"]["pose"]["position_m"], dtype=float)
        f_env = np.asarray(snap["forces"]["environment_n"], dtype=float)
        self._show_force(self.force_env, self.force_env_label, tip, f_env, "on tissue")
        handle = np.asarray(snap["master"]["pose"]["position_m"], dtype=float)
        f_fb = np.asarray(snap["forces"]["feedback_n"], dtype=float)
        self._show_force(self.force_feedback, self.force_feedback_label, handle, f_fb, "felt")
        # The hand's pull: from where the operator means the handle to be to where it is.
        target = np.asarray(snap["master"]["target"]["position_m"], dtype=float)
        self.hand_offset.visible = bool(np.linalg.norm(target - handle) > 1e-3)
        if self.hand_offset.visible:
            self.hand_offset.points = np.stack([target, handle])[None].astype(np.float32)

    def remove(self) -> None:
        """Take this drawing out of its scene (the machines, their arrows, tissue, labels and surfaces)."""
        for name in list(self.surfaces):
            self.remove_surface(name)
        # Removing a frame removes what hangs from it in the same scope.
        for handle in (self.mode_label, *self._frames.values()):
            handle.remove()

    # surfaces ---------------------------------------------------------------------------------------
    def show_surface(
        self,
        name: str,
        vertices: np.ndarray,
        faces: np.ndarray,
        colors: np.ndarray | tuple[int, int, int] | None = None,
        T_world_mesh: np.ndarray | None = None,
    ) -> viser.SceneNodeHandle:
        """Show (or replace) a surface mesh, e.g. a reconstruction, at ``T_world_mesh`` (default: fulcrum).

        A surface with the same faces and a single colour is updated in place (vertices only: cheap);
        per-vertex colours (V, 3) go through a GLB, which costs more, so stream those sparingly.
        """
        vertices = np.asarray(vertices, dtype=np.float32)
        faces = np.asarray(faces, dtype=np.uint32)
        assert vertices.ndim == 2 and vertices.shape[1] == 3, f"vertices are (V, 3), got {vertices.shape}"
        assert faces.ndim == 2 and faces.shape[1] == 3, f"faces are (F, 3), got {faces.shape}"
        T = layout.T_WORLD_FULCRUM if T_world_mesh is None else np.asarray(T_world_mesh, dtype=float)
        wxyz, p = wxyz_position(T)
        path = f"/surfaces/{name}"
        per_vertex = colors is not None and np.asarray(colors).ndim == 2
        old = self.surfaces.get(name)
        with self._server.atomic():
            if (
                isinstance(old, viser.MeshHandle)
                and not per_vertex
                and old.faces.shape == faces.shape
                and np.array_equal(old.faces, faces)
            ):
                old.vertices = vertices
                if colors is not None:
                    old.color = tuple(int(c) for c in colors)
                old.wxyz, old.position = wxyz, p
                return old
            if old is not None:
                old.remove()
            if per_vertex:
                colors = np.asarray(colors)
                if colors.dtype != np.uint8:
                    colors = np.clip(colors * 255 if colors.max() <= 1.0 else colors, 0, 255).astype(np.uint8)
                mesh = trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)
                handle = self._scene.add_mesh_trimesh(path, mesh, wxyz=wxyz, position=p)
            else:
                color = (200, 170, 150) if colors is None else tuple(int(c) for c in colors)
                handle = self._scene.add_mesh_simple(
                    path, vertices, faces, color=color, side="double", wxyz=wxyz, position=p
                )
            self.surfaces[name] = handle
        return handle

    def remove_surface(self, name: str) -> None:
        handle = self.surfaces.pop(name, None)
        if handle is not None:
            handle.remove()


#: Draws a snapshot's machines in one browser's own scene (a replay, the operator's delayed view).
SceneFactory = Callable[[viser.ClientHandle], SceneView]


def client_scene(assets_dir: Path | None, root: str, shadows: bool = False) -> SceneFactory:
    """The factory of one browser's own drawings: a :class:`SceneView` under ``root``, without the room."""

    def draw(client: viser.ClientHandle) -> SceneView:
        return SceneView(client, assets_dir, shadows=shadows, root=root, room=False)

    return draw


def hide_for(client: viser.ClientHandle, names: Iterable[str]) -> list[viser.SceneNodeHandle]:
    """The shared nodes ``names`` (their children with them) hidden in ``client``'s scene only: a node sent
    to one browser under a shared node's name replaces it there, so an invisible client-scoped frame
    shadows each. Removing the returned frames shows the shared nodes again."""
    return [client.scene.add_frame(name, show_axes=False, visible=False) for name in names]


MODE_TEXT = {
    "following": "following",
    "clutched": "clutched: master free, slave holds",
    "safety_override": "SAFETY OVERRIDE: force bound active",
    "link_lost": "LINK LOST: slave holds",
    "estop": "E-STOP",
    "paused": "paused",
    "holding": "holding",
}


def mode_text(mode: str) -> str:
    return MODE_TEXT.get(mode, mode)
