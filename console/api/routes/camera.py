"""``GET/PATCH /api/camera``: the camera arm and its scope, read and driven through the loop."""

from typing import Any

from fastapi import APIRouter

from console.api.deps import LoopDep
from console.api.schemas import CameraPatch, CameraPublic
from console.api.snapshots import ask_async
from console.sim.commands import SetCamera

router = APIRouter(tags=["camera"])

_ANSWERS: dict[int | str, dict[str, Any]] = {
    409: {"description": "A joint target while the e-stop is latched: refused, nothing moves."},
    422: {
        "description": "A field is out of range or unknown, a look-at point out of the reachable cone, "
        "a target that puts the lens within 5 mm of the tissue; nothing changed."
    },
}


@router.get("/camera", response_model=CameraPublic, summary="The camera arm and its scope")
async def read_camera(loop: LoopDep) -> dict:
    """Joints, target, the camera's pose in the fulcrum frame, mode, lens, field of view, video latency and
    whether the instrument is in view, read from the loop (a GET right after a PATCH reads it back)."""
    return await ask_async(loop, SetCamera({}))


@router.patch(
    "/camera", response_model=CameraPublic, responses=_ANSWERS, summary="Drive or set up the camera"
)
async def update_camera(patch: CameraPatch, loop: LoopDep) -> dict:
    """Set the camera's mode (fixed, clutch, follow, look_at), the pedal, the look-at point, the hand's
    mapping frame, the follow dead zone, lens angle, field of view and video latency, and a joint target the
    arm moves to at bounded speed; every field or none."""
    return await ask_async(loop, SetCamera(patch.to_patch()))
