"""``GET /api/state``: the loop's latest snapshot."""

from fastapi import APIRouter, Request, Response

from console.api.schemas import StatePublic
from console.api.snapshots import latest_snapshot

router = APIRouter(tags=["state"])


# async: reading the snapshot takes a lock for microseconds, so it needs no worker thread. Scripts poll this
# route at up to 100 Hz each, so it reads the loop and the encoder off ``app.state`` itself (what
# ``LoopDep`` and ``EncoderDep`` would return): FastAPI's dependency resolution costs more than the rest of
# the request.
@router.get("/state", response_model=StatePublic, summary="Latest snapshot of the loop (100 Hz)")
async def read_state(request: Request) -> Response:
    """Mode, poses, forces, safety, link and loop timing. Config changes show here within ~10 ms."""
    state = request.app.state
    return Response(state.encoder.encode(latest_snapshot(state.loop)), media_type="application/json")
