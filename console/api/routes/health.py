"""``GET /api/health``: liveness, no token needed."""

from fastapi import APIRouter, Response

from console import __version__
from console.api.deps import LoopDep
from console.api.schemas import HealthPublic
from console.api.snapshots import STALE_AFTER_S, snapshot_age_s

router = APIRouter(tags=["health"])


@router.get(
    "/health",
    response_model=HealthPublic,
    summary="Liveness and version (no token)",
    responses={503: {"model": HealthPublic, "description": "The loop is down or faulted."}},
)
async def health(loop: LoopDep, response: Response) -> HealthPublic:
    """200 while the loop runs; 503 when its process is gone, a tick faulted (the robot then holds) or its
    snapshots stopped (a stalled or frozen loop)."""
    alive = bool(getattr(loop, "alive", True))
    fault, age = None, snapshot_age_s(loop) if alive else None
    if alive:
        try:
            fault = (loop.snapshot().get("fault") or {}).get("error")
        except RuntimeError:  # no snapshot yet: still starting
            pass
    if not alive:
        status = "down"
    elif fault is not None:
        status = "fault"
    elif age is not None and age > STALE_AFTER_S:
        status = "stale"
    else:
        status = "ok"
    if status != "ok":
        response.status_code = 503
    age_ms = None if age is None else round(1e3 * age, 1)
    return HealthPublic(status=status, version=__version__, loop_alive=alive, fault=fault,
                        snapshot_age_ms=age_ms)  # fmt: skip
