"""Registrations for the REST API: a preoperative model onto a reconstructed surface, one job at a time.

A job runs in one worker thread, not a process as a reconstruction does: a registration takes about 2 s
(Open3D's FPFH, RANSAC and ICP, which release the GIL in their C++ loops, and numpy), holds no more memory
than its model and its surface, and its input (a loaded mesh, a reconstruction's vertices) is already in
this process, where a process would pickle it both ways. The event loop never waits for it.

A finished registration that succeeded becomes the overlay: its internal structures (the targets) moved by
the registered pose into the patient frame, which is the reconstruction's (the fulcrum frame), handed to the
3D scene through ``on_overlay``. One overlay is active at a time, the newest success's: a second organ's
tumour drawn beside the first would be a guess which to trust. ``DELETE`` removes it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from console.api.jobs import BookedManager, JobBook, new_id

#: Jobs waiting beyond this are refused (HTTP 429); each holds a model of up to MAX_MODEL_BYTES.
MAX_PENDING = 3
#: Finished registrations kept for GET; older ones are forgotten first (and their overlay removed).
HISTORY = 16
#: The overlay's scene name: ``overlay-<registration id>``.
OVERLAY_NAME = "overlay"


def on_the_tissue() -> np.ndarray:
    """``T_fulcrum_scene`` of a synthetic scene in the console: the organ under the default tissue, its top
    at the tissue's top and its seen side (the scene's +z) facing the fulcrum, as the scope sees it."""
    from console.sim.world import default_surface
    from console.vision.organ import ORGAN_SEMI_AXES_M
    from console.vision.pose import make_T

    patch = default_surface()
    R = patch.R_fulcrum_patch  # the patch's z: its outward normal, toward the fulcrum
    top = patch.origin_m + R @ np.array([0.0, 0.0, patch.height_m])
    return make_T(R, top - R @ np.array([0.0, 0.0, ORGAN_SEMI_AXES_M[2]]))


@dataclass(frozen=True)
class Overlay:
    """What the scene draws for a registration: meshes in the patient (fulcrum) frame, metres, and the
    residual in words. ``targets`` are the internal structures; ``surface`` the registered organ surface."""

    name: str
    registration: str
    targets: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (vertices (V, 3), faces (F, 3))
    surface: tuple[np.ndarray, np.ndarray]
    inlier_rmse_mm: float
    tre_mm: float | None = None

    @property
    def text(self) -> str:
        tre = "" if self.tre_mm is None else f", TRE {self.tre_mm:.1f} mm"
        return f"registration {self.registration}: inlier RMSE {self.inlier_rmse_mm:.2f} mm{tre}"

    def public(self) -> dict[str, Any]:
        return {
            "name": self.name, "registration": self.registration, "frame": "fulcrum",
            "targets": sorted(self.targets), "inlier_rmse_mm": self.inlier_rmse_mm, "tre_mm": self.tre_mm,
            "text": self.text,
        }  # fmt: skip


#: ``on_overlay(name, overlay)`` draws an overlay; ``on_overlay(name, None)`` removes it.
OverlayCallback = Callable[[str, Overlay | None], Any]


@dataclass
class RegistrationJob:
    id: str
    params: dict[str, Any]
    created_s: float
    spec: dict[str, Any] | None = field(default=None, repr=False)  # the worker's input, dropped once started
    status: str = "queued"
    progress: float = 0.0
    stage: str | None = "queued"
    started_s: float | None = None
    finished_s: float | None = None
    error: str | None = None
    result: dict[str, Any] = field(default_factory=dict)
    overlay: dict[str, Any] | None = None

    def public(self) -> dict[str, Any]:
        own = "id status progress stage created_s started_s finished_s error overlay".split()
        keys = ("T_patient_model", "fitness", "inlier_rmse_mm", "tre_mm", "succeeded", "reason")
        out = {k: getattr(self, k) for k in own} | {k: self.result.get(k) for k in keys}
        extra = {k: v for k, v in self.result.items() if k not in keys}
        return {**out, "params": dict(self.params), "details": extra or None}

    @property
    def finished(self) -> bool:
        return self.status in ("done", "failed")


class RegistrationManager(BookedManager):
    """Submit, watch and delete registrations. Thread-safe; the worker thread starts on the first submit.

    ``spec``: ``{"model": PreopModel, "points_m": (N, 3), "truth": SceneTruth | None, "init", "nonrigid"}``,
    or, for a synthetic scene generated in the worker, ``{"scene": {...synthetic_scene kwargs}, ...}``.
    """

    def __init__(
        self,
        *,
        on_overlay: OverlayCallback | None = None,
        max_pending: int = MAX_PENDING,
        history: int = HISTORY,
    ):
        self.on_overlay = on_overlay
        self._book: JobBook[RegistrationJob] = JobBook(
            "registrations", max_pending=max_pending, history=history, finished=lambda j: j.finished,
            retry_hint="; poll them and retry",
        )  # fmt: skip
        self._lock = self._book.lock
        self._wake = threading.Condition(self._lock)
        self._worker: threading.Thread | None = None
        self._closed = False
        self._active: Overlay | None = None

    # jobs ------------------------------------------------------------------------------------------
    def submit(self, spec: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            if self._closed:
                raise RuntimeError("the registration manager is closed")
            job = RegistrationJob(new_id(), dict(params), time.time(), spec=spec)
            self._book.add(job)
            if self._worker is None:
                self._worker = threading.Thread(target=self._work, daemon=True, name="registrations")
                self._worker.start()
            self._wake.notify()
            return job.public()

    def delete(self, job_id: str) -> dict[str, Any] | None:
        """Forget a job (a running one's result is dropped when it ends) and remove its overlay; its last
        public record, or None for an unknown job."""
        with self._lock:
            job = self._book.jobs.pop(job_id, None)
            if job is None:
                return None
            if job_id in self._book.pending:
                self._book.pending.remove(job_id)
            public = job.public()
        self._drop_overlay_of({job_id})
        return public

    def overlay(self) -> dict[str, Any] | None:
        """The active overlay's public form (``GET /api/state``), None when there is none."""
        with self._lock:
            return None if self._active is None else self._active.public()

    def close(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            self._closed = True
            for job_id in list(self._book.pending):
                self._fail(self._book.jobs[job_id], "the console shut down before this registration ran")
            self._book.pending.clear()
            self._wake.notify_all()
        if self._worker is not None:
            self._worker.join(timeout_s)

    # worker ----------------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._book.pending and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                job = self._book.next_pending()
                assert job is not None
                spec, job.spec = job.spec, None
                job.status, job.stage, job.started_s = "running", "starting", time.time()
            try:
                result, overlay = _run(job.id, spec or {}, lambda f, s, j=job: self._progress(j, f, s))
            except Exception as exc:  # a registration that breaks fails its job, never the worker
                with self._lock:
                    self._fail(job, f"{type(exc).__name__}: {exc}")
                continue
            self._complete(job, result, overlay)

    def _progress(self, job: RegistrationJob, fraction: float, stage: str) -> None:
        with self._lock:
            job.progress, job.stage = max(job.progress, min(1.0, max(0.0, float(fraction)))), stage

    def _complete(self, job: RegistrationJob, result: dict[str, Any], overlay: Overlay | None) -> None:
        """Draw the overlay first (outside the lock), then done: a client that sees ``done`` sees it."""
        with self._lock:
            deleted = job.id not in self._book.jobs
        shown = None
        if overlay is not None and not deleted:
            shown = self._show(overlay)
        with self._lock:
            job.result, job.overlay = result, shown
            job.status, job.progress, job.stage, job.finished_s = "done", 1.0, "done", time.time()
            before = set(self._book.jobs)
            self._book.trim()
            forgotten = before - set(self._book.jobs)
        self._drop_overlay_of(forgotten)

    def _show(self, overlay: Overlay) -> dict[str, Any]:
        out: dict[str, Any] = {"shown": False, "name": overlay.name, "error": None}
        if self.on_overlay is None:
            out["error"] = "no 3D scene is attached to this API"
        else:
            try:
                self.on_overlay(overlay.name, overlay)
                out["shown"] = True
            except Exception as exc:  # the scene is a view: its failure must not fail the registration
                out["error"] = f"{type(exc).__name__}: {exc}"
        with self._lock:
            old, self._active = self._active, overlay
        if old is not None and old.name != overlay.name and self.on_overlay is not None:
            self.on_overlay(old.name, None)
        return out

    def _drop_overlay_of(self, job_ids: set[str]) -> None:
        with self._lock:
            old = self._active
            if old is None or old.registration not in job_ids:
                return
            self._active = None
        if self.on_overlay is not None:
            self.on_overlay(old.name, None)

    def _fail(self, job: RegistrationJob, error: str) -> None:
        job.status, job.error, job.stage, job.finished_s = "failed", error, "failed", time.time()
        self._book.trim()


def overlay_name(job_id: str) -> str:
    return f"{OVERLAY_NAME}-{job_id}"


def _run(job_id: str, spec: dict[str, Any], progress) -> tuple[dict[str, Any], Overlay | None]:
    """Register (generating the synthetic scene first when asked): the public result and the overlay."""
    from console.vision.preop import PreopModel, SceneTruth, moved_scene, synthetic_scene
    from console.vision.registration import register

    model, points, truth = spec.get("model"), spec.get("points_m"), spec.get("truth")
    if "scene" in spec:
        progress(0.0, "synthetic scene")
        scene = dict(spec["scene"])
        on_tissue = scene.pop("placement", "origin") == "tissue"
        model, own_points, generated_truth = synthetic_scene(**scene)
        own_truth: SceneTruth | None = generated_truth
        if on_tissue:
            model, own_points, own_truth = moved_scene(model, own_points, on_the_tissue())
        if points is None:
            points, truth = own_points, own_truth
        else:  # another surface: the scene's truth says nothing about it
            model, truth = PreopModel(model.surface, model.targets), None
    assert model is not None and points is not None
    reg = register(model, points, init=spec["init"], nonrigid=spec["nonrigid"], truth=truth,
                   progress=progress)  # fmt: skip
    result = reg.to_json()
    if not reg.succeeded:
        return result, None
    targets = {n: (v, np.asarray(model.targets[n].faces)) for n, v in reg.targets_patient_m(model).items()}
    from console.vision.pose import transform_points

    surface = (transform_points(reg.T_patient_model, np.asarray(model.surface.vertices, float)),
               np.asarray(model.surface.faces))  # fmt: skip
    tre = reg.tre_nonrigid_mm if reg.nonrigid is not None and reg.tre_nonrigid_mm is not None else reg.tre_mm
    rmse = reg.nonrigid_rmse_mm if reg.nonrigid_rmse_mm is not None else reg.inlier_rmse_mm
    return result, Overlay(overlay_name(job_id), job_id, targets, surface, float(rmse), tre)
