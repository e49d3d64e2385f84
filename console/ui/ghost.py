"""The lab view's ghost: the slave drawn faintly where the operator's video shows it, one video delay ago.

Under delay the surgeon steers by a picture that is late (:mod:`console.ui.operator_view`); the all-seeing
lab view shows the true slave, and with this ghost also the slave of the snapshot the operator's video
shows now (the operator's view's own delayed snapshot, from the same history: no second simulation). The
gap between the two is what the delay costs the operator.

The ghost hangs from the shared :data:`~console.ui.scene.FULCRUM` frame, which a browser in the operator's
view shadows (:func:`~console.ui.scene.hide_for`): every lab browser sees it, no operator's browser does.
It is hidden while the shown snapshot is the live one (no delay, or less than a frame): it would sit
exactly on the slave and only flicker there.
"""

from __future__ import annotations

import functools
import io
from pathlib import Path

import numpy as np
import trimesh
import viser

from console.ui import layout, models
from console.ui.scene import FULCRUM, MovedPoses

#: The ghost's frame: the fulcrum's (its bodies are posed ``T_fulcrum_body``, as the slave's).
GHOST = f"{FULCRUM}/operator_ghost"
#: Faint enough to see the true slave through it.
GHOST_OPACITY = 0.35
#: The slave's bodies that never move: a ghost of them would only dim the real ones.
STILL_BODIES = frozenset({"base"})


@functools.lru_cache(maxsize=64)
def _glb_mesh(glb: bytes) -> tuple[np.ndarray, np.ndarray]:
    mesh = trimesh.load(io.BytesIO(glb), file_type="glb", force="mesh")
    assert isinstance(mesh, trimesh.Trimesh), f"a body's GLB joins into one mesh, got {mesh}"
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def body_mesh(body: models.Body) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of a body in its own frame, from its GLB or its stand-in mesh."""
    if body.glb is not None:
        return _glb_mesh(body.glb)
    assert body.vertices is not None and body.faces is not None, f"body {body.name} has no mesh"
    return body.vertices, body.faces


class OperatorGhost:
    """The ghost in the shared scene; :meth:`update` each published frame with the delayed snapshot."""

    def __init__(self, server: viser.ViserServer, assets_dir: Path | None, *, enabled: bool = True):
        self.enabled = enabled
        self.model = models.slave_model(assets_dir)  # its own: the model keeps its last drawable pose
        s = server.scene
        self.frame = s.add_frame(GHOST, show_axes=False, visible=False)
        self.bodies = {
            name: s.add_mesh_simple(
                f"{GHOST}/{name}",
                *body_mesh(body),
                color=layout.COLOR_GHOST,
                opacity=GHOST_OPACITY,
                cast_shadow=False,
                receive_shadow=False,
            )
            for name, body in self.model.bodies.items()
            if name not in STILL_BODIES
        }
        self._poses = MovedPoses(self.bodies)
        self.shown_time_s: float | None = None  # loop time of the snapshot the ghost stands at

    def update(self, shown: dict | None, live: dict) -> None:
        """Stand at ``shown`` (the snapshot the operator's video shows while the loop is at ``live``)."""
        visible = self.enabled and shown is not None and float(shown["time_s"]) < float(live["time_s"])
        self.frame.visible = visible
        if not visible or shown is None or shown["time_s"] == self.shown_time_s:
            return
        self.shown_time_s = float(shown["time_s"])
        self._poses.set({k: T for k, T in self.model.poses(shown).items() if k in self.bodies})
