"""``GET /api/health``: liveness, no token needed."""

from fastapi import APIRouter, Response

from console import __version__
from console.api.deps import LoopDep
from console.api.schemas import HealthPublic

router = APIRouter(tags=["health"])


@router.get(
    "/health",
    response_model=HealthPublic,
    summary="Liveness and version (no token)",
    responses={503: {"model": HealthPublic, "description": "The loop is down or faulted."}},
)
async def health(loop: LoopDep, response: Response) -> HealthPublic:
    """200 while the loop runs; 503 when its process is gone or a tick faulted (the robot then holds)."""
    alive = bool(getattr(loop, "alive", True))
    fault = None
    if alive:
        try:
            fault = (loop.snapshot().get("fault") or {}).get("error")
        except RuntimeError:  # no snapshot yet: still starting
            pass
    status = "ok" if alive and fault is None else ("fault" if alive else "down")
    if status != "ok":
        response.status_code = 503
    return HealthPublic(status=status, version=__version__, loop_alive=alive, fault=fault)
