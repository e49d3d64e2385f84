"""Reconstruction from the live scope (``POST /api/camera/reconstruct``): two views by the camera arm, the
second after a small joint step, reconstructed with that known motion.

The views come from the synthetic laparoscope posed by the camera arm's own kinematics
(``console.sim.camera_arm.holder(config).T_fulcrum_cam(joints)``): the arm's joints now, then those joints
plus the step. The real arm does not move: the second view is rendered at the pose the step would give, so
the loop and the operator's picture are untouched. The motion between the views is the kinematics', not
estimated (report 7.1: "camera motion would be known up to the accuracy of the manipulator"), and the
surface is registered at the first view's pose, so it lands on the tissue and can become it. The views show
the tissue of the latest snapshot without the instrument (its shaft is not tissue).

:func:`scope_job` checks a request against the live snapshot (422 naming the field, 409 when the console
cannot make the views) and gives the worker's spec; the worker renders the pair
(``console.api.reconstructions``, with :func:`console.vision.scope_frame.scope_pair`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import HTTPException, status
from fastapi.exceptions import RequestValidationError

from console.api import schemas
from console.api.scope_frames import ALBEDO_SEED
from console.kinematics.scope import JOINT_NAMES, LIVE_SCOPE, ScopeJoints
from console.sim.camera_arm import holder
from console.sim.liveconfig import CameraConfig


def invalid(field: str, msg: str) -> RequestValidationError:
    """A 422 in FastAPI's own shape, ``field`` dotted (``step.pan_rad``)."""
    return RequestValidationError([{"type": "value_error", "loc": ["body", *field.split(".")], "msg": msg}])


def _conflict(msg: str) -> HTTPException:
    return HTTPException(status.HTTP_409_CONFLICT, detail=msg)


def scope_job(
    body: schemas.ScopeReconstructionCreate, snap: dict[str, Any], current_tissue: Callable[[dict], dict]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The worker's spec and the public parameters of a reconstruction from the scope at ``snap`` (the live
    snapshot); ``current_tissue`` completes its tissue for the renderer (a mesh's vertices)."""
    from console.vision.dense import check_motion
    from console.vision.pose import Motion

    camera = snap.get("camera")
    if not camera:
        raise _conflict("this loop has no camera arm: there is no scope to take the views with")
    q1 = ScopeJoints(**{n: float(camera["joints"][n]) for n in JOINT_NAMES})
    step = body.step.model_dump()
    q2 = ScopeJoints(**{n: getattr(q1, n) + step[n] for n in JOINT_NAMES})
    error = LIVE_SCOPE.limit_error(q2)
    if error is not None:
        name = next((n for n in JOINT_NAMES if n in error), JOINT_NAMES[0])
        raise invalid(f"step.{name}", f"the second view is beyond the camera arm's limits ({error}): "
                      "step the other way")  # fmt: skip
    h = holder(CameraConfig(lens_angle_deg=float(camera["lens_angle_deg"])))
    T1, T2 = h.T_fulcrum_cam(q1), h.T_fulcrum_cam(q2)
    motion = Motion.from_poses(T1, T2)
    lo, hi = schemas.SCOPE_BASELINE_RANGE_M
    if not lo <= motion.baseline_m <= hi:
        raise invalid("step", f"the step moves the lens {1e3 * motion.baseline_m:.1f} mm; the views need "
                      f"{1e3 * lo:g}-{1e3 * hi:g} mm (pan or tilt by a few degrees)")  # fmt: skip
    try:
        check_motion(motion)  # a baseline along the optical axis (an insertion) gives no depth
    except ValueError as exc:
        raise invalid("step", str(exc)) from None
    try:
        tissue = current_tissue(snap.get("tissue") or {})
    except ValueError as exc:
        raise _conflict(str(exc)) from None
    common = {"method": body.method, "measure": body.measure, "use_as_tissue": body.use_as_tissue}
    spec = {
        "source": "scope", "tissue": tissue, "poses": [T1.tolist(), T2.tolist()],
        "joints": [q1.to_json(), q2.to_json()], "fov_deg": float(camera["fov_deg"]), "size": list(body.size),
        "seed": body.seed, "albedo_seed": ALBEDO_SEED, "pose_source": "live scope", "depth_range_m": None,
        **common,
    }  # fmt: skip
    scope = {
        "joints": q1.to_json(), "step": step, "joints2": q2.to_json(), "time_s": float(snap["time_s"]),
        "lens_angle_deg": float(camera["lens_angle_deg"]), "fov_deg": float(camera["fov_deg"]),
        "size": list(body.size), "seed": body.seed, "baseline_m": motion.baseline_m,
    }  # fmt: skip
    return spec, {"scope": scope, **common}
