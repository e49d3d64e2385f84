"""The registration overlay ("X-ray eyes"): a registered model's internal structures, translucent.

Drawn as shared nodes under ``/overlays/<name>``, a root of their own: the operator's browser hides the
shared ``/fulcrum`` (it draws its own, delayed), so nodes under another root show in every view, the lab's
and the operator's. The frame is posed at ``T_world_fulcrum``: the meshes come in the patient frame, which
is the reconstruction's (the fulcrum frame). A checkbox shows or hides them, and a line gives the residual.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import viser

from console.ui import layout
from console.ui.frames import wxyz_position

ROOT = "/overlays"
#: Targets bright and half opaque (seen through the tissue surface they sit under); the registered organ
#: surface faint, so the reconstruction stays readable beneath it.
TARGET_COLORS = ((255, 80, 60), (70, 140, 255), (250, 210, 60), (120, 220, 120))
TARGET_OPACITY = 0.75
SURFACE_COLOR, SURFACE_OPACITY = (220, 220, 235), 0.15
NO_OVERLAY = "No overlay: a succeeded registration (POST /api/registrations) draws one."


class OverlayLayer:
    """Draws one overlay at a time (``show``), removes it (``remove``); ``container``: the GUI's place for
    the checkbox and the residual (none: no GUI, e.g. a test's scene)."""

    def __init__(self, server: viser.ViserServer, *, container: Any = None):
        self._server = server
        self._lock = threading.Lock()
        self.frames: dict[str, viser.FrameHandle] = {}
        self.nodes: dict[str, list[viser.SceneNodeHandle]] = {}
        self.visible = True
        self.shown: Any = None
        self.text: Any = None
        self.target: Any = None
        #: Each target's centroid in the patient (fulcrum) frame, of the overlay drawn now.
        self.centroids: dict[str, np.ndarray] = {}
        #: ``look_at(point_fulcrum_m, client)``: the scope turns to a picked target (set by the console).
        self.look_at: Any = None
        #: ``see_through(on)``: the tissue drawn translucent while an overlay shows (set by the console).
        self.see_through: Any = None
        #: ``add_waypoint(point_fulcrum_m, client)``: a plan's waypoint over a target (set by the console).
        self.add_waypoint: Any = None
        if container is not None:
            with container, server.gui.add_folder("Overlay"):
                self.shown = server.gui.add_checkbox("Show the overlay", True)
                self.text = server.gui.add_markdown(NO_OVERLAY)
                self.target = server.gui.add_dropdown("Target", ("(none)",))
                aim = server.gui.add_button("Point the scope at the target", hint="The camera's look_at mode")
                over = server.gui.add_button(
                    "Add a waypoint over the target",
                    hint="To the Supervisory tab's plan: where the line from the trocar to the target meets "
                    "the tissue",
                )

            @self.shown.on_update
            def _(_event) -> None:
                self.set_visible(bool(self.shown.value))

            @aim.on_click
            def _(event) -> None:
                point = self.centroids.get(str(self.target.value))
                if point is not None and self.look_at is not None:
                    self.look_at(point, event.client)

            @over.on_click
            def _(event) -> None:
                point = self.centroids.get(str(self.target.value))
                if point is not None and self.add_waypoint is not None:
                    self.add_waypoint(point, event.client)

    def __call__(self, name: str, overlay) -> None:
        """A registration manager's ``on_overlay``: draw ``overlay`` (an ``Overlay`` of
        :mod:`console.api.registrations`), or remove ``name``'s for None."""
        if overlay is None:
            self.remove(name)
        else:
            self.show(overlay)

    def show(self, overlay) -> None:
        wxyz, p = wxyz_position(layout.T_WORLD_FULCRUM)
        base = f"{ROOT}/{overlay.name}"
        with self._lock, self._server.atomic():
            self._remove(overlay.name)
            s = self._server.scene
            frame = s.add_frame(base, wxyz=wxyz, position=p, show_axes=False, visible=self.visible)
            nodes: list[viser.SceneNodeHandle] = []
            vertices, faces = overlay.surface
            nodes.append(s.add_mesh_simple(
                f"{base}/surface", np.asarray(vertices, np.float32), np.asarray(faces, np.uint32),
                color=SURFACE_COLOR, opacity=SURFACE_OPACITY, side="double", cast_shadow=False,
            ))  # fmt: skip
            self.centroids = {}
            for i, (target, (v, f)) in enumerate(sorted(overlay.targets.items())):
                nodes.append(s.add_mesh_simple(
                    f"{base}/{target}", np.asarray(v, np.float32), np.asarray(f, np.uint32),
                    color=TARGET_COLORS[i % len(TARGET_COLORS)], opacity=TARGET_OPACITY, side="double",
                    cast_shadow=False,
                ))  # fmt: skip
                self.centroids[target] = np.mean(v, axis=0)
            # The residual's label at the organ's end along the fulcrum's x, beside the targets rather than
            # over them (a label hides what is behind it).
            beside = np.asarray(vertices, float)[int(np.argmax(np.asarray(vertices, float)[:, 0]))]
            nodes.append(s.add_label(f"{base}/residual", overlay.text, position=beside))
            self.frames[overlay.name], self.nodes[overlay.name] = frame, nodes
        if self.text is not None:
            self.text.content = f"**{overlay.text}** ({', '.join(sorted(overlay.targets)) or 'no targets'})"
        if self.target is not None and self.centroids:
            self.target.options = tuple(sorted(self.centroids))
        self._tell_see_through()

    def remove(self, name: str) -> None:
        with self._lock:
            self._remove(name)
        if self.text is not None and not self.frames:
            self.text.content = NO_OVERLAY
        self._tell_see_through()

    def _remove(self, name: str) -> None:
        self.centroids = {}
        frame = self.frames.pop(name, None)
        self.nodes.pop(name, None)
        if frame is not None:
            frame.remove()  # and what hangs from it

    def set_visible(self, visible: bool) -> None:
        with self._lock:
            self.visible = visible
            for frame in self.frames.values():
                frame.visible = visible
        self._tell_see_through()

    def _tell_see_through(self) -> None:
        if self.see_through is not None:
            self.see_through(self.visible and bool(self.frames))
