"""``GET/PATCH /api/config``: the live config, read and changed through the loop."""

from fastapi import APIRouter, Request

from console.api.deps import BEARER_SECURITY, check_token, signed_loop
from console.api.schemas import ConfigPatch, ConfigPublic
from console.api.snapshots import ask_async
from console.sim.commands import PatchConfig

router = APIRouter(tags=["config"])

# Scripts change the config while they poll the state, so like ``GET /api/state`` these routes do without
# FastAPI dependencies (whose resolution costs more than the rest of a PATCH): each checks the token
# itself, as the ``Authenticated`` dependency of the other routers does behind the token middleware, and
# reads the loop off ``app.state``. In the app the middleware answers a wrong token 401 before the body is
# read; mounted without it, a PATCH body is validated first (a bad one is a 422), and the handler that
# reaches the loop still runs only with the token.


@router.get(
    "/config",
    response_model=ConfigPublic,
    summary="The live config",
    openapi_extra={"security": BEARER_SECURITY},
)
async def read_config(request: Request) -> dict:
    check_token(request, request.headers.get("authorization"))
    # An empty patch asks the loop itself, so a GET right after a PATCH reads the PATCH back; the
    # snapshot's copy can be up to one publish period (10 ms) older.
    return await ask_async(signed_loop(request), PatchConfig({}))


@router.patch(
    "/config",
    response_model=ConfigPublic,
    summary="Change part of the live config",
    responses={422: {"description": "A field is out of range or unknown; nothing changed."}},
    openapi_extra={"security": BEARER_SECURITY},
)
async def update_config(patch: ConfigPatch, request: Request) -> dict:
    """Apply all fields or none: on any error the config stays as it was. Every browser sees the change."""
    check_token(request, request.headers.get("authorization"))
    return await ask_async(signed_loop(request), PatchConfig(patch.to_patch()))
