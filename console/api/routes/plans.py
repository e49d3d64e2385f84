"""Supervisory plans: ``POST /api/plans``, ``GET /api/plans/{id}``, ``POST /api/plans/{id}/abort``.

A plan is checked whole by the loop before it is queued (a waypoint out of reach, inside the tissue, or a
press at or above the force bound is 422 naming the waypoint; nothing changes); it then travels to the
slave with the forward delay, and its progress comes back with the backward delay (``GET`` shows both
sides' times). An abort acts on the slave after the forward delay; the e-stop acts at once.
"""

from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from console.api.deps import LoopDep
from console.api.schemas import PlanRequest
from console.api.snapshots import ask_async
from console.sim.client import LoopError
from console.sim.commands import AbortPlan, ReadPlan, SubmitPlan
from console.sim.snapshot import PlanPublic

router = APIRouter(tags=["plans"])

_REFUSED: dict[int | str, dict[str, Any]] = {
    409: {"description": "Not now: not in the supervisory mode, the e-stop latched, or a plan under way."},
    422: {"description": "A waypoint is refused (its index in loc); nothing changed."},
}
_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "No plan of that id."}}


async def _ask(loop, command) -> Any:
    try:
        return await ask_async(loop, command)
    except LoopError as exc:
        if exc.type == "PlanNotFound":
            return JSONResponse({"detail": str(exc)}, status_code=404)
        raise


@router.post("/plans", response_model=PlanPublic, responses=_REFUSED, summary="Send a supervisory plan")
async def submit_plan(body: PlanRequest, loop: LoopDep) -> Any:
    """Waypoints of the tool tip (fulcrum frame); the mode must be supervisory (``PATCH /api/config``)."""
    waypoints = [w.model_dump(exclude_none=True) for w in body.waypoints]
    return await _ask(loop, SubmitPlan(waypoints))


@router.get("/plans/{plan_id}", response_model=PlanPublic, responses=_NOT_FOUND, summary="A plan's state")
async def read_plan(plan_id: int, loop: LoopDep) -> Any:
    """State (queued, sent, running, done, aborted, failed), current waypoint, per-waypoint results, and the
    times on both sides of the channel."""
    return await _ask(loop, ReadPlan(plan_id))


@router.post(
    "/plans/{plan_id}/abort", response_model=PlanPublic, responses=_NOT_FOUND, summary="Abort a plan"
)
async def abort_plan(plan_id: int, loop: LoopDep) -> Any:
    """The abort reaches the slave after the forward delay; a press releases first."""
    return await _ask(loop, AbortPlan(plan_id))
