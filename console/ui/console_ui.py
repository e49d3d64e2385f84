"""The browser console: a viser scene and GUI driven by the loop's snapshots, sending it commands.

:class:`ConsoleUI` builds the scene (:mod:`~console.ui.scene`), the handle gizmo (:mod:`~console.ui.handle`),
the control panel (:mod:`~console.ui.panels`), the readouts (:mod:`~console.ui.status`) and the live plots
(:mod:`~console.ui.plots`) on a server it is given, and runs one publisher thread. Each frame the publisher
takes the latest snapshot, updates everything inside one ``server.atomic()`` block (browsers apply the frame
as a whole) and flushes, so a change reaches the browser in a couple of milliseconds rather than at viser's
next send window. It publishes at :data:`~console.config.SCENE_RATE_HZ`, never at the loop rate.

The UI talks to the loop only through its client: callbacks send commands, the publisher reads snapshots.
With a recordings directory the publisher also draws each browser's replay (:mod:`~console.ui.replay`) to
that browser alone; the shared scene and readouts always show the live loop.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import viser

from console.config import SCENE_RATE_HZ
from console.ui.bindings import ConfigBindings
from console.ui.camera_panel import CameraPanel
from console.ui.control_lease import LeasePanel, Signer, may_drive
from console.ui.ghost import OperatorGhost
from console.ui.handle import GIZMO_NODE, HandleGizmo
from console.ui.maps_panel import MapsPanel
from console.ui.operator_view import OPERATOR_ROOT, OperatorViews
from console.ui.overlay import OverlayLayer
from console.ui.palpation_panel import PalpationPanel
from console.ui.panels import ControlPanel
from console.ui.phantom import PredictivePhantom
from console.ui.plots import LivePlots
from console.ui.presence import Presence
from console.ui.reconstruction_panel import ReconstructionPanel
from console.ui.scene import SceneView, client_scene
from console.ui.scope_take import ScopeTake
from console.ui.status import StatusView
from console.ui.supervisory_panel import SupervisoryPanel
from console.ui.theme import panel_style

DEFAULT_ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets"


def _controllers() -> dict[str, Any]:
    from console.sim.liveconfig import controller_specs

    return controller_specs()


#: The publisher thread runs this much nicer than the rest of the process (Linux: per thread).
PUBLISHER_NICENESS = 5


def _yield_to_the_loop() -> None:
    """Lower this thread's scheduling priority: on a busy machine the 1 kHz loop process should win the
    CPU over drawing, and a late frame costs nothing but a late frame."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), PUBLISHER_NICENESS)
    except (AttributeError, OSError):
        pass  # not Linux, or not allowed: draw at normal priority


class ConsoleUI:
    """``ConsoleUI(server, loop).start()``; ``stop()`` ends the publisher (the server is the caller's).

    ``loop`` is a :class:`~console.sim.client.LoopClient` or anything with its ``snapshot``, ``send`` and
    ``call`` methods. ``controllers`` defaults to the controller registry of ``console.teleop``.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        loop,
        *,
        assets_dir: Path | str | None = DEFAULT_ASSETS_DIR,
        controllers: dict[str, Any] | None = None,
        rate_hz: float = SCENE_RATE_HZ,
        shadows: bool = False,
        recordings_dir: Path | str | None = None,
        recorder=None,
    ):
        self.server = server
        self.loop = loop
        self.rate_hz = float(rate_hz)
        snap = loop.snapshot()
        controllers = _controllers() if controllers is None else controllers
        assets = Path(assets_dir) if assets_dir is not None else None
        panel_style(server)
        # A server behind the sign-in gate (console.ui.origin.gated_viser_server) signs its browsers in:
        # every command then goes signed with who sent it.
        signed = getattr(server, "console_signin", None) is not None
        self.signer = Signer(server, signed)
        self.bindings = ConfigBindings(server, loop, sign=self.signer.sign)
        self.status = StatusView(server)
        self.panel = ControlPanel(
            server, self.bindings, controllers, snap["config"], drive_per_browser=signed
        )
        self.plots = LivePlots(server, self.panel.tab_plots, self.panel.tab_safety)
        self.scene = SceneView(server, assets, shadows=shadows)
        self.lease_panel: LeasePanel | None = None
        self.gizmo = HandleGizmo(server, loop, sign=self.signer.sign, may_drive=self._may_drive)
        self.operator = OperatorViews(
            server, client_scene(assets, OPERATOR_ROOT, shadows), self.gizmo, getattr(loop, "history", None)
        )
        self.ghost = OperatorGhost(server, assets)
        self.phantom = PredictivePhantom(server, assets)
        self.supervisory = SupervisoryPanel(
            server, self.bindings, snap["config"], lambda: getattr(self.scene, "tissue_patch", None),
            container=self.panel.tabs.add_tab("Supervisory"),
        )  # fmt: skip
        self.supervisory.signer = self.signer
        self.palpation = PalpationPanel(
            server, self.bindings, loop, container=self.panel.tabs.add_tab("Palpation")
        )
        self.camera: CameraPanel | None = None
        self.camera_tab: Any = None
        self.scope_take: ScopeTake | None = None
        if snap.get("camera"):  # a loop with a camera arm
            self.camera_tab = self.panel.tabs.add_tab("Camera")
            self.camera = CameraPanel(
                server, self.bindings, snap["camera"], container=self.camera_tab, per_browser=signed
            )
        with self.panel.tab_teleop:
            self.view_choice = server.gui.add_button_group("View (this browser)", ("Lab", "Operator's"))
            self.ghost_box = server.gui.add_checkbox(
                "Ghost of the operator's view", self.ghost.enabled,
                hint="In the lab view, the slave also where the operator's video shows it now (one video "
                "delay ago), faintly; not drawn while the video is not late",
            )  # fmt: skip
            self.rotate = server.gui.add_checkbox(
                "Rotate the handle too", False, hint="Show the rotation rings (off: a drag only moves it)"
            )
            self.presence = Presence(server, self.gizmo, signed)
            if signed:
                self.lease_panel = LeasePanel(server, loop, self.signer, self.bindings, GIZMO_NODE)

        @self.rotate.on_update
        def _(_event) -> None:
            self.gizmo.allow_rotation(bool(self.rotate.value))

        @self.ghost_box.on_update
        def _(_event) -> None:
            self.ghost.enabled = bool(self.ghost_box.value)

        @self.view_choice.on_click
        def _(event) -> None:
            # Each browser chooses its own: the lab's all-seeing view or the scope's, as late as its video.
            if event.client is not None:
                self.operator.choose(event.client, event.target.value == "Operator's")

        self.replay = None
        if recordings_dir is not None:
            from console.ui.replay import ReplayPanel
            from console.ui.replay_session import REPLAY_ROOT

            # A recording replays in the browser that opened it (its banner, above the live status, and its
            # scene); the publisher draws those too. The live scene and commands stay the loop's.
            tab = self.panel.tabs.add_tab("Recordings")
            self.replay = ReplayPanel(
                server, recordings_dir, loop=loop, recorder=recorder, container=tab,
                draw=client_scene(assets, REPLAY_ROOT, shadows),
                banner_order=self.status.markdown.order - 0.5,
            )  # fmt: skip
            self.replay.signer = self.signer
        self.maps: MapsPanel | None = None
        self.reconstructions: ReconstructionPanel | None = None
        self.overlay: OverlayLayer | None = None  # a registration's, under the Reconstruction tab's
        self.frames = 0  # frames published (tests, benchmarks)
        self.frame_s = np.zeros(256)  # wall time per published frame, ring buffer
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_snap: dict | None = None
        self.publish(snap)

    def add_maps(self, maps_dir: Path | str) -> ConsoleUI:
        """A Maps tab over ``maps_dir`` (the stability maps run through the REST API)."""
        self.maps = MapsPanel(self.server, maps_dir, container=self.panel.tabs.add_tab("Maps"))
        return self

    def add_reconstructions(self, desk) -> ConsoleUI:
        """A Reconstruction tab over ``desk`` (a ``console.api.reconstruction_desk.ReconstructionDesk``: the
        REST API's reconstructions), whose surfaces the scene shows through :meth:`show_reconstruction`; with
        a camera arm, the Camera tab gets its "Reconstruct from the scope" button over the same desk."""
        tab = self.panel.tabs.add_tab("Reconstruction")
        self.reconstructions = ReconstructionPanel(self.server, desk, self.scene, container=tab)
        self.reconstructions.signer = self.signer
        self.overlay = OverlayLayer(self.server, container=tab)
        self.overlay.look_at = self._look_at
        self.overlay.see_through = self._see_through
        self.overlay.add_waypoint = self.supervisory.add_over
        if self.camera_tab is not None:  # the Camera tab's "Reconstruct from the scope", below its sliders
            self.scope_take = ScopeTake(self.server, desk, container=self.camera_tab)
            self.scope_take.signer = self.signer
        return self

    # lifecycle --------------------------------------------------------------------------------------
    def start(self) -> ConsoleUI:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="console-ui-publisher", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        for panel in (self.maps, self.reconstructions, self.scope_take):
            if panel is not None:
                panel.close()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self) -> ConsoleUI:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # publishing -------------------------------------------------------------------------------------
    def _run(self) -> None:
        _yield_to_the_loop()
        period = 1.0 / self.rate_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            try:
                snap = self.loop.snapshot()
                # A new snapshot is a new object; a paused loop still publishes them (its config may change).
                if snap is not self._last_snap:
                    self.publish(snap)
            except Exception:
                self._count_error()
            if self.replay is not None:
                try:
                    self.replay.step(self._last_snap)  # each replaying browser's frame, to it alone
                except Exception:
                    self._count_error()
            next_t += period
            delay = next_t - time.perf_counter()
            if delay < -period:
                next_t = time.perf_counter()  # fell behind (e.g. a big mesh went out): do not burst
            elif delay > 0:
                self._stop.wait(delay)

    def _count_error(self) -> None:
        """One bad frame must not end the console: count it, say why once in a while."""
        self.errors += 1
        if self.errors <= 3 or self.errors % 500 == 0:
            traceback.print_exc()

    def _may_drive(self, who: int | None) -> bool:
        """Whether browser ``who`` may move the master now (always, unless browsers sign in)."""
        if not self.signer.enabled or who is None:
            return True
        last = self._last_snap or {}
        return may_drive(self.signer.actor(who), last.get("lease"))

    def publish(self, snap: dict) -> None:
        """Draw one snapshot: scene, gizmo, widgets, readouts, plots; one atomic frame, then flush."""
        t0 = time.perf_counter()
        self.palpation.read_map(snap)  # the loop's answer awaited outside the atomic frame
        with self.server.atomic():
            self.scene.update(snap)
            self.gizmo.update(snap)
            self.panel.sync(snap)
            self.status.update(snap)
            self.presence.tick()
            if self.lease_panel is not None:
                self.lease_panel.tick(snap)
            self.plots.push(snap)
            if self.camera is not None:
                self.camera.sync(snap)
            shown = self.operator.push(snap, self._lag_s(snap))  # what the operator's video shows now
            self.ghost.update(shown, snap)
            self.phantom.update(snap)
            self.supervisory.sync(snap)
            self.palpation.sync(snap)
        self.server.flush()
        self.operator.draw(shown, snap)  # each operator's browser its delayed site, to it alone
        self._last_snap = snap
        self.frame_s[self.frames % len(self.frame_s)] = time.perf_counter() - t0
        self.frames += 1

    def _lag_s(self, snap: dict) -> float:
        """How long ago the loop took ``snap`` (0 when the loop cannot say, or has a newer one already)."""
        age = getattr(self.loop, "snapshot_age_s", None)
        if age is None or self.loop.snapshot() is not snap:
            return 0.0
        return float(age() or 0.0)

    # surfaces ---------------------------------------------------------------------------------------
    def show_surface(self, name: str, vertices, faces, colors=None, T_world_mesh=None):
        """Show or replace a surface mesh (e.g. a depth reconstruction) registered at ``T_world_mesh``."""
        return self.scene.show_surface(name, vertices, faces, colors, T_world_mesh)

    def show_reconstruction(self, name: str, mesh) -> None:
        """A reconstruction manager's scene callback: a vertex-coloured ``trimesh.Trimesh`` in the fulcrum
        frame, shown under ``/surfaces/<name>``."""
        self.show_surface(name, mesh.vertices, mesh.faces, np.asarray(mesh.visual.vertex_colors)[:, :3])

    def remove_surface(self, name: str) -> None:
        self.scene.remove_surface(name)

    def _look_at(self, point_fulcrum_m, client) -> None:
        """The scope onto a picked point (an overlay's target): the camera's look_at mode, as a browser's
        shift+click on the tissue does; refused (and that browser told) outside the reachable cone."""
        from console.sim.commands import SetCamera

        point = [float(x) for x in point_fulcrum_m]
        self.bindings.call(SetCamera({"mode": "look_at", "look_at_m": point}), client)

    def show_overlay(self, name: str, overlay) -> None:
        """A registration manager's ``on_overlay``: draw a registered model's targets (None: remove them)."""
        if self.overlay is None:
            self.overlay = OverlayLayer(self.server)
            self.overlay.see_through = self._see_through
        self.overlay(name, overlay)

    def _see_through(self, on: bool) -> None:
        """The lab's and every operator's view draw the tissue translucent while an overlay shows."""
        self.scene.set_see_through(on)
        self.operator.set_see_through(on)
