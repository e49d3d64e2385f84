"""``/api/tissue`` and ``/api/tactile``: the palpation scene, the taxel frames, the stiffness map.

The scene is set through the loop (``PATCH /api/tissue``, the instructor's: it is the session's set-up); the
latest frame the master received comes from the snapshot; the map from the loop, which builds it.
"""

from __future__ import annotations

import io
from typing import Any

from fastapi import APIRouter, HTTPException, Response, status

from console.api.deps import LoopDep
from console.api.snapshots import ask_async, latest_snapshot, snapshot_age_s
from console.api.tactile_schemas import TactileFramePublic, TactileMapPublic, TissuePatchIn, TissuePublic
from console.sim.commands import ReadTactileMap, SetTissueScene

router = APIRouter(tags=["tissue"])

#: The loop may refuse a tissue command (a world without palpation, a scene removed meanwhile).
_REFUSED: dict[int | str, dict[str, Any]] = {409: {"description": "The loop refused the command."}}
_NO_SCENE: dict[int | str, dict[str, Any]] = {
    404: {"description": "No palpation scene is set: PATCH /api/tissue with a scene first."},
    **_REFUSED,
}


@router.get("/tissue", response_model=TissuePublic, responses=_REFUSED, summary="The tissue and its scene")
async def read_tissue(loop: LoopDep) -> dict:
    return await ask_async(loop, SetTissueScene({}))


_REFUSED_PATCH: dict[int | str, dict[str, Any]] = {
    422: {"description": "A field is out of range or an inclusion outside the patch; nothing changed."},
    **_REFUSED,
}


@router.patch(
    "/tissue", response_model=TissuePublic, responses=_REFUSED_PATCH, summary="Set the palpation scene"
)
async def update_tissue(body: TissuePatchIn, loop: LoopDep) -> dict:
    """A named scene (``single-inclusion``, ``two-inclusions``, ``vessel``, ``random`` with a seed,
    ``uniform``), custom inclusions, or ``default`` (the console's own tissue back); the layer's stiffness;
    ``reveal`` to show a hidden scene. The slave then feels the pressure over its face, and the taxel
    frames travel back to the master with the force channel's delay."""
    return await ask_async(loop, SetTissueScene(body.to_patch()))


def _require_scene(loop) -> dict:
    tactile = latest_snapshot(loop).get("tactile")
    if tactile is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=_NO_SCENE[404]["description"])
    return tactile


@router.get("/tactile", response_model=TactileFramePublic, responses=_NO_SCENE, summary="The taxel frame")
async def read_tactile(loop: LoopDep) -> dict:
    """The latest frame the master received (rows x cols, kPa), its time stamp and its age."""
    frame = dict(_require_scene(loop))
    age = snapshot_age_s(loop)
    if frame.get("age_ms") is not None and age is not None:
        frame["age_ms"] = frame["age_ms"] + 1e3 * age  # the snapshot aged too since it was published
    return frame


@router.get(
    "/tactile/map", response_model=TactileMapPublic, responses=_NO_SCENE, summary="The stiffness map so far"
)
async def read_tactile_map(loop: LoopDep) -> dict:
    """Relative stiffness ``k / k_s`` estimated from the taxels' pressure and indentation where the tool
    pressed (1 mm cells over the patch), null where it never pressed."""
    _require_scene(loop)
    return await ask_async(loop, ReadTactileMap())


@router.get(
    "/tactile/map.png",
    response_class=Response,
    responses={**_NO_SCENE, 200: {"content": {"image/png": {}}}},
    summary="The stiffness map as a picture",
)
async def read_tactile_map_png(loop: LoopDep) -> Response:
    """The map in viridis from the layer's stiffness (dark) to the stiffest found (bright), grey where the
    tool never pressed; x down, y across, as the map's rows."""
    _require_scene(loop)
    m = await ask_async(loop, ReadTactileMap())
    return Response(map_png(m["stiffness_ratio"]), media_type="image/png")


def map_png(rows: list[list[float | None]]) -> bytes:
    """The stiffness map as a PNG (:func:`console.plant.tactile.map_rgb`)."""
    from PIL import Image

    from console.plant.tactile import map_rgb

    out = io.BytesIO()
    Image.fromarray(map_rgb(rows)).save(out, format="PNG")
    return out.getvalue()
