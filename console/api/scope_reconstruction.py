"""Reconstruction from the live scope (``POST /api/camera/reconstruct``): two views by the camera arm, the
second after a small joint step, reconstructed with that known motion.

The views come from the synthetic laparoscope posed by the camera arm's own kinematics
(``console.sim.camera_arm.holder(config).T_fulcrum_cam(joints)``). By default the arm moves
(:func:`step_arm`): the first view at its joints now, then the arm steps to the second view at its bounded
speed, the second view is taken at the joints it reports having reached, and it goes back. With
``move_arm`` false the arm stays and the second view is rendered at the pose the step would give (the loop
and the operator's picture untouched). Either way the motion between the views is the kinematics', not
estimated (report 7.1: "camera motion would be known up to the accuracy of the manipulator"), and the
surface is registered at the first view's pose, so it lands on the tissue and can become it. The views show
the tissue of the first view's snapshot without the instrument (its shaft is not tissue).

:func:`scope_job` checks a request against the live snapshot (422 naming the field, 409 when the console
cannot make the views) and gives the worker's spec; the worker renders the pair
(``console.api.reconstructions``, with :func:`console.vision.scope_frame.scope_pair`).
"""

from __future__ import annotations

import contextlib
import time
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


#: The arm's step to the second view and back must be done within this (s); 5 degrees at 30 degrees/s
#: take 0.17 s.
ARM_STEP_TIMEOUT_S = 3.0
#: A loop whose time has not moved on for this long is not ticking (paused, or a stand-in): no waiting (s).
STILL_LOOP_S = 0.3
#: The arm counts as at the second view once each joint is this close to its target (rad, m).
ARM_REACHED = 1e-6


class ArmTimeout(RuntimeError):
    """The camera arm did not reach the second view in time."""


def step_arm(call: Callable[[Any], Any], snapshot: Callable[[], dict], q2: ScopeJoints) -> ScopeJoints:
    """Move the camera arm to ``q2`` (``call`` sends the command, signed as whoever asked) and wait until
    the snapshot shows it standing there: the joints it reached. ArmTimeout if it does not get there in
    :data:`ARM_STEP_TIMEOUT_S`; the loop's refusal (the lease, the mode, the tissue) as it comes."""
    from console.sim.commands import SetCamera

    call(SetCamera({"joints": q2.to_json()}))
    start = time.monotonic()
    first_s = None  # the loop time of the first snapshot read
    while True:
        snap = snapshot()
        camera = snap.get("camera") or {}
        joints = camera.get("joints") or {}
        if (
            joints
            and not camera.get("moving")
            and all(abs(float(joints[n]) - getattr(q2, n)) <= ARM_REACHED for n in JOINT_NAMES)
        ):
            return ScopeJoints(**{n: float(joints[n]) for n in JOINT_NAMES})
        first_s = snap.get("time_s") if first_s is None else first_s
        waited = time.monotonic() - start
        if waited > STILL_LOOP_S and snap.get("time_s") == first_s:
            raise ArmTimeout("the loop is not ticking (paused?), so the arm cannot step to the second view: "
                             "start it, or send move_arm false")  # fmt: skip
        if waited > ARM_STEP_TIMEOUT_S:
            raise ArmTimeout(f"the camera arm did not reach the second view in {ARM_STEP_TIMEOUT_S:g} s")
        time.sleep(0.01)


def take_with_arm(
    body: schemas.ScopeReconstructionCreate,
    call: Callable[[Any], Any],
    snapshot: Callable[[], dict],
    current_tissue: Callable[[dict], dict],
) -> tuple[dict[str, Any], dict[str, Any]]:
    """:func:`scope_job` with the arm moved to the second view and back (``body.move_arm``), or kept still.
    The checks run before anything moves; the arm goes back to the first view whatever happens."""
    from console.sim.commands import SetCamera

    snap = snapshot()
    still = scope_job(body, snap, current_tissue)  # every refusal before the arm moves
    if not body.move_arm:
        return still
    mode = snap["camera"]["mode"]
    if mode in ("follow", "look_at"):
        raise _conflict(f"the camera's {mode} mode drives the arm: set the mode to fixed (or clutch), or "
                        "send move_arm false to render the second view in place")  # fmt: skip
    q1, q2 = _views(body, snap["camera"])
    try:
        reached = step_arm(call, snapshot, q2)
    except ArmTimeout as exc:
        raise _conflict(str(exc)) from None
    finally:
        with contextlib.suppress(Exception):  # back to the first view; a refusal here changes nothing
            call(SetCamera({"joints": q1.to_json()}))
    return scope_job(body, snap, current_tissue, reached=reached)


def _views(
    body: schemas.ScopeReconstructionCreate, camera: dict[str, Any]
) -> tuple[ScopeJoints, ScopeJoints]:
    """The joints of the two views: the arm's now, and those plus the request's step."""
    q1 = ScopeJoints(**{n: float(camera["joints"][n]) for n in JOINT_NAMES})
    step = body.step.model_dump()
    return q1, ScopeJoints(**{n: getattr(q1, n) + step[n] for n in JOINT_NAMES})


def scope_job(
    body: schemas.ScopeReconstructionCreate,
    snap: dict[str, Any],
    current_tissue: Callable[[dict], dict],
    reached: ScopeJoints | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The worker's spec and the public parameters of a reconstruction from the scope at ``snap`` (the live
    snapshot); ``current_tissue`` completes its tissue for the renderer (a mesh's vertices). ``reached``:
    the joints the arm reported at the second view (None: the step's, the arm not moved)."""
    from console.vision.dense import check_motion
    from console.vision.pose import Motion

    camera = snap.get("camera")
    if not camera:
        raise _conflict("this loop has no camera arm: there is no scope to take the views with")
    q1, q2 = _views(body, camera)
    step = body.step.model_dump()
    error = LIVE_SCOPE.limit_error(q2)
    if error is not None:
        name = next((n for n in JOINT_NAMES if n in error), JOINT_NAMES[0])
        raise invalid(f"step.{name}", f"the second view is beyond the camera arm's limits ({error}): "
                      "step the other way")  # fmt: skip
    if reached is not None:
        q2 = reached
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
        "arm_moved": reached is not None,
    }  # fmt: skip
    return spec, {"scope": scope, **common}
