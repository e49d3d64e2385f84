"""The Camera tab: the robot-held laparoscope's joints, lens, field of view and video latency.

The lens angle, field of view and video latency are fields of the live config's ``camera`` and are bound
like every config widget (:class:`~console.ui.bindings.ConfigBindings`). The joint sliders send the camera
arm a target (``SetCamera``, as ``PATCH /api/camera`` does); the arm moves there at its bounded speed, and
the sliders follow the arm's target when it changes elsewhere (another browser, the REST API, a reset).
"""

from __future__ import annotations

import math
import time
from typing import Any

import viser

from console.sim.commands import SetCamera
from console.ui.bindings import PENDING_S, ConfigBindings

LENSES = ("0", "30", "45")
#: Joint sliders: (joint, label, unit to SI, step).
JOINTS = (
    ("pan_rad", "Pan (deg)", math.radians(1.0), 0.5),
    ("tilt_rad", "Tilt (deg)", math.radians(1.0), 0.5),
    ("insertion_m", "Insertion (mm)", 1e-3, 1.0),
    ("roll_rad", "Roll (deg)", math.radians(1.0), 1.0),
)


class CameraPanel:
    def __init__(self, server: viser.ViserServer, bindings: ConfigBindings, camera: dict, *, container=None):
        self.bindings = bindings
        gui = server.gui
        with container if container is not None else gui.add_folder("Camera"):
            self.view = gui.add_markdown(_in_view(camera))
            self.sliders: dict[str, Any] = {}
            self._touched: dict[str, float] = {}  # joint -> when a browser last moved its slider
            for joint, label, unit, step in JOINTS:
                lo, hi = (round(v / unit, 1) for v in camera["limits"][joint])
                now = round(camera["target"][joint] / unit, 1)
                self.sliders[joint] = gui.add_slider(
                    label, lo, hi, step, now, hint="The camera arm moves there at its top speed"
                )
            lens = gui.add_dropdown("Lens angle (deg)", LENSES, initial_value=f"{camera['lens_angle_deg']:g}")
            fov = gui.add_slider("Field of view (deg)", 68.0, 90.0, 1.0, float(camera["fov_deg"]),
                                 hint="Diagonal; report 7: 68 degrees")  # fmt: skip
            latency = gui.add_slider("Video latency (ms)", 0.0, 500.0, 5.0, float(camera["video_latency_ms"]),
                                     hint="Added to the backward delay in the operator's view")  # fmt: skip
        bindings.bind(lens, ("camera", "lens_angle_deg"), to_gui=lambda v: f"{v:g}", to_cfg=float)
        bindings.bind(fov, ("camera", "fov_deg"))
        bindings.bind(latency, ("camera", "video_latency_ms"))
        for joint, _label, unit, _step in JOINTS:
            self._wire(joint, unit)

    def _wire(self, joint: str, unit: float) -> None:
        slider = self.sliders[joint]

        @slider.on_update
        def _(event) -> None:
            if self.bindings.syncing:
                return
            self._touched[joint] = time.monotonic()
            self.bindings.call(SetCamera({"joints": {joint: float(slider.value) * unit}}), event.client)

    def sync(self, snap: dict) -> None:
        """The sliders at the arm's target (unless a browser moved one within the last second), the
        tool-in-view line."""
        camera = snap.get("camera")
        if not camera:
            return
        now = time.monotonic()
        with self.bindings.quiet():
            for joint, _label, unit, _step in JOINTS:
                slider = self.sliders[joint]
                value = round(camera["target"][joint] / unit, 1)
                if slider.value != value and now - self._touched.get(joint, -math.inf) > PENDING_S:
                    slider.value = value
        text = _in_view(camera)
        if text != self.view.content:
            self.view.content = text


def _in_view(camera: dict) -> str:
    seen = "in view" if camera.get("tool_in_view") else "**out of view**"
    return f"The instrument's tip is {seen} of the scope ({camera['mode']} camera)."
