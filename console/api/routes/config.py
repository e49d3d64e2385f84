"""``GET/PATCH /api/config``: the live config, read and changed through the loop."""

from fastapi import APIRouter

from console.api.deps import LoopDep
from console.api.schemas import ConfigPatch, ConfigPublic
from console.api.snapshots import ask
from console.sim.commands import PatchConfig

router = APIRouter(tags=["config"])


@router.get("/config", response_model=ConfigPublic, summary="The live config")
def read_config(loop: LoopDep) -> dict:
    # An empty patch asks the loop itself, so a GET right after a PATCH reads the PATCH back; the
    # snapshot's copy can be up to one publish period (10 ms) older.
    return ask(loop, PatchConfig({}))


@router.patch(
    "/config",
    response_model=ConfigPublic,
    summary="Change part of the live config",
    responses={422: {"description": "A field is out of range or unknown; nothing changed."}},
)
def update_config(patch: ConfigPatch, loop: LoopDep) -> dict:
    """Apply all fields or none: on any error the config stays as it was. Every browser sees the change."""
    return ask(loop, PatchConfig(patch.to_patch()))
