"""``GET /api/health``: liveness, no token needed."""

from fastapi import APIRouter

from console import __version__
from console.api.deps import LoopDep
from console.api.schemas import HealthPublic

router = APIRouter(tags=["health"])


@router.get("/health", response_model=HealthPublic, summary="Liveness and version (no token)")
async def health(loop: LoopDep) -> HealthPublic:
    return HealthPublic(version=__version__, loop_alive=bool(getattr(loop, "alive", True)))
