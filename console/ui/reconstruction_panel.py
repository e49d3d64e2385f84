"""The Reconstruction tab of the browser console: take a synthetic pair of the tissue or upload one, follow
the job's progress, list the surfaces, show or hide each, make one the tissue, restore the default tissue.

It works through a desk (:class:`console.api.reconstruction_desk.ReconstructionDesk`: the REST API's
checks and job manager), so surfaces reconstructed by scripts appear here too. Surfaces are drawn by the
manager's scene callback under ``/surfaces/reconstruction-<id>`` in the fulcrum frame; this tab labels
each, shows the newest alone, and turns every browser's camera to a new one. The jobs are polled every
:data:`POLL_S` while the console runs.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import viser

from console.ui import layout
from console.ui.scene import SceneView

POLL_S = 0.25
NO_SURFACE = "(none yet)"
SIZES = ("160x120", "320x240", "640x480")
HELP = (
    "Reconstruct the tissue's surface from two laparoscope images. **Take a synthetic pair** renders the "
    "current tissue as the scope sees it from its default pose; or upload a left and a right image taken "
    "about that pose (68° scope pivoting about the fulcrum, the lens moved sideways by the baseline). The "
    "surface lands where the scope saw it; **Use as tissue** makes it the tissue the slave touches."
)
#: A framed surface fills about this fraction of the view's height.
FRAME_FILL = 0.6
#: The direction the camera frames a surface from: above it, turned towards the room's default view.
FRAME_FROM = np.array(layout.CAMERA_POSITION) - np.array(layout.CAMERA_LOOK_AT)


def _label(job: dict[str, Any]) -> str:
    mesh = job.get("mesh") or {}
    return f"{job['id']} · {job['source']} · {mesh.get('vertices', 0):,} vertices"


def status_line(job: dict[str, Any]) -> str:
    """One job in words: its stage and progress while it runs, its result or its reason when it ended."""
    head = f"**{job['id']}** {job['status']}"
    if job["status"] == "failed":
        return f"{head}: {job.get('error')}"
    if job["status"] == "done":
        total_s = ((job.get("stats") or {}).get("timing_s") or {}).get("total_s") or 0.0
        line = f"{head} in {total_s:.1f} s: {(job.get('mesh') or {}).get('vertices', 0):,} vertices"
        scene = job.get("scene") or {}
        return line if scene.get("shown") else f"{line}; not shown: {scene.get('error')}"
    return f"{head}: {job.get('stage') or ''} ({job['progress']:.0%})"


def framing(vertices_world: np.ndarray, fov_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """``(position, look_at)`` of a camera that sees the surface ``vertices_world`` (N, 3) whole."""
    v = np.asarray(vertices_world, float)
    centre = np.median(v, axis=0)
    radius = float(np.percentile(np.linalg.norm(v - centre, axis=1), 98))
    distance = max(radius, 0.01) / math.tan(0.5 * fov_rad) / FRAME_FILL
    direction = FRAME_FROM / np.linalg.norm(FRAME_FROM)
    return centre + distance * direction, centre


class ReconstructionPanel:
    def __init__(self, server: viser.ViserServer, desk, scene: SceneView, *, container=None):
        self.server, self.desk, self.scene = server, desk, scene
        #: Signed-in browsers (console.ui.control_lease.Signer), set by the console; None: all may.
        self.signer: Any = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._known: dict[str, str] = {}  # job id -> scene name, surfaces labelled and listed
        self._labels: dict[str, str] = {}  # dropdown label -> job id
        self._uploads: dict[str, tuple[str, bytes]] = {}
        self._last: tuple[float, str] | None = None
        gui = server.gui
        with container if container is not None else gui.add_folder("Reconstruction"):
            gui.add_markdown(HELP)
            self.size: Any = gui.add_dropdown("Image size", SIZES, initial_value="320x240")
            self.take = gui.add_button(
                "Take a synthetic pair", hint="Render the tissue from the scope, then reconstruct it"
            )
            self.left = gui.add_upload_button(
                "Upload left image", mime_type="image/*", hint="Camera 1: the surface's frame"
            )
            self.right = gui.add_upload_button(
                "Upload right image", mime_type="image/*", hint="Same size, the lens moved sideways"
            )
            self.baseline = gui.add_number("Baseline (mm)", 10.0, min=2.0, max=30.0, step=0.5,
                                           hint="How far the lens moved between the two images")  # fmt: skip
            self.run_upload = gui.add_button("Reconstruct the upload", disabled=True)
            # Any: viser types these values as read-only, though it sets them
            self.progress: Any = gui.add_progress_bar(0.0)
            self.status = gui.add_markdown("*No reconstruction yet.*")
            self.choice: Any = gui.add_dropdown("Surface", (NO_SURFACE,))
            self.shown: Any = gui.add_checkbox("Show the surface", True)
            self.use = gui.add_button(
                "Use as tissue", hint="The chosen surface becomes the tissue the slave touches"
            )
            self.restore = gui.add_button("Restore default tissue", hint="The tissue the console starts with")
            self.tissue = gui.add_markdown("")
        self._wire()
        self._wire_surfaces()
        self._thread = threading.Thread(target=self._poll, name="reconstruction-panel", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()

    # actions ------------------------------------------------------------------------------------------
    def _wire(self) -> None:
        @self.take.on_click
        def _(event) -> None:
            if self._refuses(event, "operator", "a reconstruction"):
                return
            w, h = (int(s) for s in str(self.size.value).split("x"))
            self._submit(lambda: self.desk.take_synthetic((w, h)))

        @self.left.on_upload
        def _(_event) -> None:
            self._uploaded("image1", self.left.value)

        @self.right.on_upload
        def _(_event) -> None:
            self._uploaded("image2", self.right.value)

        @self.run_upload.on_click
        def _(event) -> None:
            if self._refuses(event, "operator", "a reconstruction"):
                return
            baseline_m = float(self.baseline.value) * 1e-3
            with self._lock:
                pair = self._uploads.get("image1"), self._uploads.get("image2")
            if pair[0] is None or pair[1] is None:
                self._say("Upload both images first.")
                return
            self._submit(lambda: self.desk.upload(pair[0], pair[1], baseline_m))

    def _wire_surfaces(self) -> None:
        @self.choice.on_update
        def _(_event) -> None:
            name = self._chosen_name()
            handle = self.scene.surfaces.get(name) if name else None
            self.shown.value = bool(handle is not None and handle.visible)

        @self.shown.on_update
        def _(_event) -> None:
            name = self._chosen_name()
            handle = self.scene.surfaces.get(name) if name else None
            if handle is not None:
                handle.visible = bool(self.shown.value)

        @self.use.on_click
        def _(event) -> None:
            if self._refuses(event, "instructor", "changing the tissue"):
                return
            job_id = self._labels.get(str(self.choice.value))
            if job_id is None:
                self._tissue_text("No surface to use yet.")
                return
            self._act(lambda: self.desk.use_as_tissue(job_id), lambda job: (
                f"The tissue is now **{job['tissue']['name']}** (revision {job['tissue']['revision']})."
            ))  # fmt: skip

        @self.restore.on_click
        def _(event) -> None:
            if self._refuses(event, "instructor", "changing the tissue"):
                return
            self._act(
                self.desk.restore_default_tissue, lambda _r: "The tissue is the **default** tissue again."
            )

    def _refuses(self, event, role: str, what: str) -> bool:
        """A browser without ``role`` is refused (console.ui.control_lease.Signer; none: all may)."""
        return self.signer is not None and self.signer.refuses(event.client, role, what)

    def _uploaded(self, key: str, file) -> None:
        if file is None or not file.content:
            self._say(f"The {'left' if key == 'image1' else 'right'} image is empty.")
            return
        with self._lock:
            self._uploads[key] = (file.name, bytes(file.content))
            ready = len(self._uploads) == 2
        self.run_upload.disabled = not ready
        self._say(f"{file.name} ready as the {'left' if key == 'image1' else 'right'} image.")

    def _submit(self, start) -> None:
        try:
            job = start()
        except ValueError as exc:  # the desk's Refused: the reason, and nothing started
            self._say(f"Refused: {exc}")
            return
        self.progress.value = 0.0
        self._say(f"Reconstruction {job['id']} {job['status']}.")

    def _act(self, action, describe) -> None:
        try:
            self._tissue_text(describe(action()))
        except ValueError as exc:
            self._tissue_text(f"Refused: {exc}")

    def _say(self, text: str) -> None:
        self.status.content = text

    def _tissue_text(self, text: str) -> None:
        self.tissue.content = text

    def _chosen_name(self) -> str | None:
        job_id = self._labels.get(str(self.choice.value))
        return None if job_id is None else self._known.get(job_id)

    # polling ------------------------------------------------------------------------------------------
    def _poll(self) -> None:
        while not self._stop.wait(POLL_S):
            try:
                self.refresh()
            except Exception:  # a job forgotten meanwhile, a scene node replaced: read again next time
                continue

    def refresh(self) -> None:
        """The newest job's progress and status, any newly finished surface listed, shown and framed, and the
        surfaces of forgotten jobs removed."""
        jobs = self.desk.jobs()
        self._forget({job["id"] for job in jobs})
        if not jobs:
            return
        newest = jobs[0]
        percent, line = round(100.0 * float(newest["progress"]), 1), status_line(newest)
        if (percent, line) != self._last:  # nothing is sent to the browsers while nothing changes
            self._last = percent, line
            self.progress.value = percent
            self.status.content = line
        for job in reversed(jobs):  # oldest first, so the newest is shown last
            scene = job.get("scene") or {}
            if job["status"] == "done" and scene.get("shown") and job["id"] not in self._known:
                self._add(job, scene["name"])

    def _forget(self, kept: set[str]) -> None:
        """Surfaces of jobs the manager no longer keeps leave the list and the scene (a tissue made from one
        stays the tissue)."""
        gone = [job_id for job_id in self._known if job_id not in kept]
        if not gone:
            return
        for job_id in gone:
            self.scene.remove_surface(self._known.pop(job_id))
        self._labels = {label: job_id for label, job_id in self._labels.items() if job_id not in gone}
        options = tuple(self._labels)[::-1] or (NO_SURFACE,)
        self.choice.options = options
        if self.choice.value not in options:
            self.choice.value = options[0]

    def _add(self, job: dict[str, Any], name: str) -> None:
        handle = self.scene.surfaces.get(name)
        arrays = self.desk.surface(job["id"])
        if handle is None or arrays is None:
            return
        for other in self._known.values():  # the newest alone, the others listed
            old = self.scene.surfaces.get(other)
            if old is not None:
                old.visible = False
        self._known[job["id"]] = name
        vertices = np.asarray(arrays[0], float)
        self.server.scene.add_label(f"/surfaces/{name}/label", f"reconstruction {job['id']}",
                                    position=tuple(np.median(vertices, axis=0)))  # fmt: skip
        label = _label(job)
        self._labels[label] = job["id"]
        self.choice.options = tuple(self._labels)[::-1]
        self.choice.value = label
        self.shown.value = True
        self.frame(vertices)

    def frame(self, vertices_fulcrum: np.ndarray) -> None:
        """Turn every connected browser's camera to the surface (fulcrum-frame vertices)."""
        T = layout.T_WORLD_FULCRUM
        world = np.asarray(vertices_fulcrum, float) @ T[:3, :3].T + T[:3, 3]
        for client in self.server.get_clients().values():
            position, look_at = framing(world, float(client.camera.fov))
            with client.atomic():
                client.camera.position = position  # moves look_at along: set it after
                client.camera.look_at = look_at
