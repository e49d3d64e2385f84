"""``GET /api/camera/frame.png`` and ``POST /api/camera/reconstruct``: what the robot-held scope sees.

The picture is the operator's: as late as the video (:mod:`console.api.scope_frames`). The reconstruction
takes two views of the live tissue with a known step of the arm's joints and runs as a job of
``/api/reconstructions`` (:mod:`console.api.scope_reconstruction`), listed, shown and usable as the tissue as
the others are.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, HTTPException, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool

from console.api import schemas
from console.api.deps import LoopDep
from console.api.jobs import QueueFull
from console.api.routes.reconstructions import PATH, ReconstructionsDep, with_links
from console.api.scope_frames import DEFAULT_SIZE_PX, SIDE_RANGE_PX, NoPicture, ScopeFrames
from console.api.scope_reconstruction import take_with_arm
from console.api.snapshots import CALL_TIMEOUT_S, latest_snapshot

router = APIRouter(prefix="/camera", tags=["camera"])


async def get_scope_frames(request: Request) -> ScopeFrames:
    return request.app.state.scope_frames


ScopeFramesDep = Annotated[ScopeFrames, Depends(get_scope_frames)]
_LO, _HI = SIDE_RANGE_PX
WidthPx = Annotated[int, Query(ge=_LO, le=_HI, description=f"Picture width (px), {_LO}..{_HI}.")]
HeightPx = Annotated[int, Query(ge=_LO, le=_HI, description=f"Picture height (px), {_LO}..{_HI}.")]

_PNG = {"image/png": {"schema": {"type": "string", "format": "binary"}}}


@router.get(
    "/frame.png",
    response_class=Response,
    summary="The scope's picture, as late as the operator's video",
    responses={
        200: {"description": "PNG; headers X-Shown-Time-S and X-Video-Delay-Ms.", "content": _PNG},
        409: {"description": "No picture now: no camera arm, or a tissue this console cannot render."},
        422: {"description": "A size outside the range."},
    },
)
async def scope_frame(
    loop: LoopDep, frames: ScopeFramesDep, width_px: WidthPx = DEFAULT_SIZE_PX[0],
    height_px: HeightPx = DEFAULT_SIZE_PX[1],
) -> Response:  # fmt: skip
    """The tissue and the instrument's shaft through the robot-held scope (its pose, lens angle and field
    of view) as the operator's video shows them now: the loop's state one backward delay plus the video
    latency ago. ``X-Shown-Time-S`` is the loop time of that state, ``X-Video-Delay-Ms`` the delay."""
    live = latest_snapshot(loop)
    history = getattr(loop, "history", None)
    try:
        frame = await run_in_threadpool(frames.frame, history, live, (width_px, height_px))
    except NoPicture as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    headers = {"X-Shown-Time-S": f"{frame.shown_time_s:.6f}", "X-Video-Delay-Ms": f"{1e3 * frame.delay_s:g}",
               "Cache-Control": "no-store"}  # fmt: skip
    return Response(frame.png, media_type="image/png", headers=headers)


@router.post(
    "/reconstruct",
    response_model=schemas.ReconstructionPublic,
    status_code=status.HTTP_202_ACCEPTED,
    summary="Reconstruct the tissue from two views of the live scope",
    responses={
        409: {"description": "No camera arm, or a tissue this console cannot render."},
        422: {"description": "A step or size out of range, or a step that gives no stereo; nothing started."},
        429: {"description": "Too many reconstructions waiting."},
    },
)
async def reconstruct_from_scope(
    loop: LoopDep,
    jobs: ReconstructionsDep,
    response: Response,
    body: Annotated[schemas.ScopeReconstructionCreate | None, Body()] = None,
) -> Any:
    """Two views of the live tissue by the camera arm's scope: at its joints now and after ``step`` (by
    default a 5-degree pan): the arm steps there at its bounded speed, the second view is taken at the
    joints it reached, and it goes back (``move_arm`` false: the arm stays, the second view rendered at the
    step's pose). Reconstructed with that known motion (no estimation) and registered at the first view's
    pose, the job runs as ``POST /api/reconstructions`` ones do: poll ``GET /api/reconstructions/{id}``;
    the surface shows in the scene and can become the tissue (``POST /api/reconstructions/{id}/tissue``)."""
    body = body if body is not None else schemas.ScopeReconstructionCreate()
    latest_snapshot(loop)  # a loop that is gone or stalled: 503 before anything moves
    spec, params = await run_in_threadpool(
        take_with_arm,
        body,
        lambda c: loop.call(c, timeout_s=CALL_TIMEOUT_S),
        loop.snapshot,
        jobs.current_tissue,
    )
    try:
        job = jobs.submit("scope", spec, params)
    except QueueFull as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc)) from exc
    response.headers["Location"] = f"{PATH}/{job['id']}"
    return with_links(job)
