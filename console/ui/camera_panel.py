"""The Camera tab: the robot-held laparoscope's mode, joints, lens, field of view and video latency.

The mode, the frame the hand is mapped in, the follow dead zone, the lens angle, field of view and video
latency are fields of the live config's ``camera`` and are bound like every config widget
(:class:`~console.ui.bindings.ConfigBindings`). The joint sliders (:class:`CameraDrive`) send the camera
arm a target (``SetCamera``, as ``PATCH /api/camera`` does); the arm moves there at its bounded speed, and
the sliders follow the arm's target when it changes elsewhere (another browser, the REST API, a reset).
The camera pedal checkbox holds the pedal down (clutch mode) until it is cleared; shift+click on the
tissue in any view points the scope at the clicked point (look_at mode). When browsers sign in, the pedal
and the sliders are in each browser's own Control box, disabled where that browser may not drive.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import viser

from console.sim.commands import LookAtRay, SetCamera
from console.sim.liveconfig import CAMERA_MODES, MAPPING_FRAMES
from console.ui import layout
from console.ui.bindings import PENDING_S, ConfigBindings

LENSES = ("0", "30", "45")
MODE_HINT = ("fixed: holds its joints; clutch: the pedal lets the master drive it; follow: keeps the tip in "
             "view; look_at: turns to the shift+clicked point")  # fmt: skip
#: Joint sliders: (joint, label, unit to SI, step).
JOINTS = (
    ("pan_rad", "Pan (deg)", math.radians(1.0), 0.5),
    ("tilt_rad", "Tilt (deg)", math.radians(1.0), 0.5),
    ("insertion_m", "Insertion (mm)", 1e-3, 1.0),
    ("roll_rad", "Roll (deg)", math.radians(1.0), 1.0),
)


class CameraDrive:
    """The widgets that move the scope: the camera pedal and the joint sliders, in ``gui`` (the shared
    panel's, or one browser's own: its Control box when browsers sign in, where they are disabled for a
    browser that may not drive). The sliders send the arm a target (``SetCamera``); they follow the arm's
    target when it changes elsewhere, unless moved here within :data:`~console.ui.bindings.PENDING_S`."""

    def __init__(self, gui, bindings: ConfigBindings, camera: dict):
        self.bindings = bindings
        # Any: viser's stubs declare an input's value read-only, though it is set to show a change.
        self.pedal: Any = gui.add_checkbox(
            "Camera pedal held", bool(camera.get("pedal")),
            hint="Clutch mode: while held the master moves the scope and the instrument holds",
        )  # fmt: skip
        self.sliders: dict[str, Any] = {}
        self._touched: dict[str, float] = {}  # joint -> when a browser last moved its slider
        for joint, label, unit, step in JOINTS:
            lo, hi = (round(v / unit, 1) for v in camera["limits"][joint])
            now = round(camera["target"][joint] / unit, 1)
            self.sliders[joint] = gui.add_slider(
                label, lo, hi, step, now, hint="The camera arm moves there at its top speed"
            )
            self._wire(joint, unit)

        @self.pedal.on_update
        def _(event) -> None:
            if not self.bindings.syncing:
                self.bindings.call(SetCamera({"pedal": bool(self.pedal.value)}), event.client)

    def _wire(self, joint: str, unit: float) -> None:
        slider = self.sliders[joint]

        @slider.on_update
        def _(event) -> None:
            if self.bindings.syncing:
                return
            self._touched[joint] = time.monotonic()
            self.bindings.call(SetCamera({"joints": {joint: float(slider.value) * unit}}), event.client)

    def sync(self, camera: dict) -> None:
        """The sliders at the arm's target (unless moved here within the last second), the pedal as held."""
        now = time.monotonic()
        with self.bindings.quiet():
            for joint, _label, unit, _step in JOINTS:
                slider = self.sliders[joint]
                value = round(camera["target"][joint] / unit, 1)
                if slider.value != value and now - self._touched.get(joint, -math.inf) > PENDING_S:
                    slider.value = value
            pedal = bool(camera.get("pedal"))
            if self.pedal.value != pedal:
                self.pedal.value = pedal

    def set_disabled(self, disabled: bool) -> None:
        for handle in (self.pedal, *self.sliders.values()):
            if handle.disabled != disabled:
                handle.disabled = disabled


class CameraPanel:
    """The Camera tab. ``per_browser``: the console signs browsers in, and the pedal and the joint sliders
    are in each browser's Control box instead (:mod:`console.ui.control_lease`)."""

    def __init__(
        self,
        server: viser.ViserServer,
        bindings: ConfigBindings,
        camera: dict,
        *,
        container=None,
        per_browser: bool = False,
    ):
        self.bindings = bindings
        self.drive: CameraDrive | None = None
        gui = server.gui
        with container if container is not None else gui.add_folder("Camera"):
            self.view = gui.add_markdown(_in_view(camera))
            mode = gui.add_dropdown("Mode", CAMERA_MODES, initial_value=camera["mode"], hint=MODE_HINT)
            if per_browser:
                gui.add_markdown(
                    "*The camera pedal and the joints are in your Control box, for whoever drives.*"
                )
            else:
                self.drive = CameraDrive(gui, bindings, camera)
                self.pedal, self.sliders = self.drive.pedal, self.drive.sliders
            frame = gui.add_dropdown(
                "Hand mapped in", MAPPING_FRAMES, initial_value=camera.get("mapping_frame", "lab"),
                hint="lab: fixed registration; scope: the hand to the right moves the tool right on screen"
            )  # fmt: skip
            dead_zone = gui.add_slider(
                "Follow dead zone (deg)", 1.0, 30.0, 1.0, float(camera.get("follow_dead_zone_deg", 12.0)),
                hint="Follow re-centres once the tip is this far off the axis",
            )  # fmt: skip
            lens = gui.add_dropdown("Lens angle (deg)", LENSES, initial_value=f"{camera['lens_angle_deg']:g}")
            fov = gui.add_slider("Field of view (deg)", 68.0, 90.0, 1.0, float(camera["fov_deg"]),
                                 hint="Diagonal; report 7: 68 degrees")  # fmt: skip
            latency = gui.add_slider("Video latency (ms)", 0.0, 500.0, 5.0, float(camera["video_latency_ms"]),
                                     hint="Added to the backward delay in the operator's view")  # fmt: skip
        bindings.bind(mode, ("camera", "mode"))
        bindings.bind(frame, ("camera", "mapping_frame"))
        bindings.bind(dead_zone, ("camera", "follow_dead_zone_deg"))
        bindings.bind(lens, ("camera", "lens_angle_deg"), to_gui=lambda v: f"{v:g}", to_cfg=float)
        bindings.bind(fov, ("camera", "fov_deg"))
        bindings.bind(latency, ("camera", "video_latency_ms"))

        @server.scene.on_click(modifier="shift")
        def _(event) -> None:
            origin, direction = fulcrum_ray(event.ray_origin, event.ray_direction)
            self.bindings.call(LookAtRay(origin, direction), event.client)

    def sync(self, snap: dict) -> None:
        """The drive's sliders and pedal (when they are here), the tool-in-view line."""
        camera = snap.get("camera")
        if not camera:
            return
        if self.drive is not None:
            self.drive.sync(camera)
        text = _in_view(camera)
        if text != self.view.content:
            self.view.content = text


Vec3 = tuple[float, float, float]


def fulcrum_ray(origin_world, direction_world) -> tuple[Vec3, Vec3]:
    """A click's ray (viser's world frame) in the fulcrum frame the loop works in."""
    T = layout.T_WORLD_FULCRUM
    ox, oy, oz = (float(x) for x in T[:3, :3].T @ (np.asarray(origin_world, dtype=float) - T[:3, 3]))
    dx, dy, dz = (float(x) for x in T[:3, :3].T @ np.asarray(direction_world, dtype=float))
    return (ox, oy, oz), (dx, dy, dz)


def _in_view(camera: dict) -> str:
    seen = "in view" if camera.get("tool_in_view") else "**out of view**"
    error = camera.get("pointing_error_deg")
    aim = "look-at point" if camera["mode"] == "look_at" else "tip"
    off = f", {error:.0f} deg off the axis to the {aim}" if error is not None else ""
    return f"The instrument's tip is {seen} of the scope{off} ({camera['mode']} camera)."
