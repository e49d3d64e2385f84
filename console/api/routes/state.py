"""``GET /api/state``: the loop's latest snapshot."""

from fastapi import APIRouter, Response

from console.api.deps import EncoderDep, LoopDep
from console.api.schemas import StatePublic
from console.api.snapshots import latest_snapshot

router = APIRouter(tags=["state"])


# async: reading the snapshot takes a lock for microseconds, so it needs no worker thread.
@router.get("/state", response_model=StatePublic, summary="Latest snapshot of the loop (100 Hz)")
async def read_state(loop: LoopDep, encoder: EncoderDep) -> Response:
    """Mode, poses, forces, safety, link and loop timing. Config changes show here within ~10 ms."""
    return Response(encoder.encode(latest_snapshot(loop)), media_type="application/json")
