"""``GET /api/state``: the loop's latest snapshot."""

from fastapi import APIRouter, Request, Response

from console.api.deps import BEARER_SECURITY, check_token
from console.api.schemas import StatePublic
from console.api.snapshots import latest_snapshot, with_age

router = APIRouter(tags=["state"])


# Scripts poll this route at up to 100 Hz each, and FastAPI's dependency resolution costs more than the
# rest of the request, so the route does without dependencies: it checks the token itself (as the
# ``Authenticated`` dependency of the other routers does, behind the token middleware) and reads the loop
# and the encoder off ``app.state`` (what ``LoopDep`` and ``EncoderDep`` would return). async: reading the
# snapshot takes a lock for microseconds, so it needs no worker thread.
@router.get(
    "/state",
    response_model=StatePublic,
    summary="Latest snapshot of the loop (100 Hz)",
    openapi_extra={"security": BEARER_SECURITY},
)
async def read_state(request: Request) -> Response:
    """Mode, poses, forces, safety, link and loop timing. Config changes show here within ~10 ms."""
    check_token(request, request.headers.get("authorization"))
    state = request.app.state
    body = with_age(
        state.encoder.encode(latest_snapshot(state.loop)),
        state.loop,
        state.recorder,
        getattr(state, "registrations", None),
    )
    return Response(body, media_type="application/json")
