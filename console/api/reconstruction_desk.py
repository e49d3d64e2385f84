"""What the browser's Reconstruction tab asks of the reconstructions, through the REST API's own checks.

The tab (:mod:`console.ui.reconstruction_panel`) is in the layer beside the API and cannot import it; the
console hands it a :class:`ReconstructionDesk`. A synthetic take and an upload go through the same checks
as ``POST /api/reconstructions`` (the same 422 reasons, as a :class:`Refused` message), into the same job
manager, so the tab and scripts see the same jobs. The Camera tab's "Reconstruct from the scope" button
(:mod:`console.ui.scope_take`) goes through :meth:`ReconstructionDesk.take_from_scope` the same way.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Callable
from typing import Any

from fastapi import HTTPException
from fastapi.exceptions import RequestValidationError
from starlette.datastructures import FormData, UploadFile

from console.api import schemas
from console.api.reconstructions import NotReady, NotUsable, ReconstructionManager
from console.api.routes.reconstructions import check_upload, synthetic_job

#: The tab's upload: the report's laparoscope (68 degrees diagonal).
UPLOAD_FOV_DEG = 68.0
#: Each of the camera arm's commands of a take from the scope is answered within this (s).
ARM_CALL_TIMEOUT_S = 2.0


class Refused(ValueError):
    """Input the reconstructions refuse (the message says which field and why); nothing was started."""


def _reason(exc: Exception) -> str:
    if isinstance(exc, RequestValidationError):
        parts = []
        for e in exc.errors():
            field = ".".join(str(p) for p in e.get("loc", ()) if p != "body")
            parts.append(f"{field}: {e.get('msg')}" if field else str(e.get("msg")))
        return "; ".join(parts)
    if isinstance(exc, HTTPException):
        return str(exc.detail)
    return str(exc)


class ReconstructionDesk:
    """Submit, list and use reconstructions for the browser; every refusal is a :class:`Refused`."""

    def __init__(self, manager: ReconstructionManager):
        self.manager = manager

    def take_synthetic(self, size_px: tuple[int, int], seed: int = 0) -> dict[str, Any]:
        """A synthetic pair of the current tissue from the scope's default pose, reconstructed."""
        body = {"synthetic": {"seed": seed, "size": list(size_px), "scene": "tissue"}}
        try:
            spec, params = synthetic_job(schemas.ReconstructionCreate.model_validate(body), self.manager)
            return self.manager.submit("synthetic", spec, params)
        except (RequestValidationError, HTTPException, ValueError, RuntimeError) as exc:
            raise Refused(_reason(exc)) from None

    def take_from_scope(self, sign: Callable[[Any], Any] | None = None) -> dict[str, Any]:
        """Two views of the live tissue by the camera arm's scope, the arm stepping to the second after the
        default joint step and back (``POST /api/camera/reconstruct`` without a body), reconstructed with
        that known motion. ``sign`` signs the arm's commands as the browser that asked (the lease)."""
        from console.api.scope_reconstruction import take_with_arm

        loop = self.manager.loop
        if loop is None:
            raise Refused("no loop is attached: there is no scope to take the views with")
        sign = sign or (lambda command: command)
        try:
            body = schemas.ScopeReconstructionCreate()
            call = lambda command: loop.call(sign(command), timeout_s=ARM_CALL_TIMEOUT_S)  # noqa: E731
            spec, params = take_with_arm(body, call, loop.snapshot, self.manager.current_tissue)
            return self.manager.submit("scope", spec, params)
        except (RequestValidationError, HTTPException, ValueError, RuntimeError) as exc:
            raise Refused(_reason(exc)) from None

    def upload(
        self, image1: tuple[str, bytes], image2: tuple[str, bytes], baseline_m: float
    ) -> dict[str, Any]:
        """Two uploaded images ``(filename, bytes)`` taken as a synthetic pair is (the scope about its
        default pose, the lens moved sideways by ``baseline_m``), reconstructed with that motion and
        registered at the first image's pose."""
        from console.vision import Motion, ScopeHolder
        from console.vision.synthetic import stereo_joints
        from console.vision.tissue_scene import DEFAULT_SCOPE_JOINTS

        if not (math.isfinite(baseline_m) and baseline_m > 0):
            raise Refused(f"baseline_m: need a positive distance, got {baseline_m}")
        try:
            q1, q2 = stereo_joints(float(baseline_m), DEFAULT_SCOPE_JOINTS.insertion_m)
        except ValueError as exc:
            raise Refused(f"baseline_m: {exc}") from None
        holder = ScopeHolder()
        T1, T2 = holder.T_fulcrum_cam(q1), holder.T_fulcrum_cam(q2)
        motion = Motion.from_poses(T1, T2).to_json()
        fields = {"fov_deg": str(UPLOAD_FOV_DEG), "motion": json.dumps(motion),
                  "pose": json.dumps({"T_fulcrum_cam": T1.tolist()})}  # fmt: skip
        items: list[tuple[str, Any]] = list(fields.items())
        for key, (name, data) in (("image1", image1), ("image2", image2)):
            items.append((key, UploadFile(io.BytesIO(data), filename=name, size=len(data))))
        try:
            spec, params = check_upload(FormData(items))
            return self.manager.submit("upload", spec, params)
        except (RequestValidationError, HTTPException, ValueError, RuntimeError) as exc:
            raise Refused(_reason(exc)) from None

    def jobs(self) -> list[dict[str, Any]]:
        """All jobs the manager remembers, newest first (as ``GET /api/reconstructions`` lists them)."""
        return self.manager.list()

    def job(self, job_id: str) -> dict[str, Any] | None:
        """One job's public record (as ``GET /api/reconstructions/{id}``), None once forgotten."""
        return self.manager.get(job_id)

    def surface(self, job_id: str):
        return self.manager.surface(job_id)

    def use_as_tissue(self, job_id: str) -> dict[str, Any]:
        try:
            job = self.manager.use_as_tissue(job_id)
        except (NotReady, NotUsable) as exc:
            raise Refused(str(exc)) from None
        if job is None:
            raise Refused(f"no reconstruction {job_id!r} (history is bounded)")
        return job

    def restore_default_tissue(self) -> dict[str, Any]:
        try:
            return self.manager.restore_default_tissue()
        except Exception as exc:  # NotUsable, or the loop's refusal or timeout
            raise Refused(f"the default tissue was not restored: {exc}") from None
