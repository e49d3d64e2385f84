"""``/api/maps``: stability maps over delay x stiffness x gains, run beside the console (``console map``)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse

from console.api.jobs import QueueFull
from console.api.maps import PLOTS, MapManager
from console.api.schemas import MapCreate, MapPublic, MapsPublic

router = APIRouter(prefix="/maps", tags=["maps"])

_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "No such map."}}


def _maps(request: Request) -> MapManager:
    return request.app.state.maps


def grid_json(body: MapCreate) -> dict[str, Any]:
    """The body as a grid (ranges expanded), or 422 naming the field."""
    from console.sim.maps import MapError, parse_axis

    def axis(value, loc: list) -> list[float]:
        if isinstance(value, list):
            return value
        try:
            return list(parse_axis(value, ".".join(map(str, loc))))
        except MapError as exc:
            raise _invalid(loc, str(exc), value) from None

    return {
        "controllers": body.controllers, "delay_ms": axis(body.delay_ms, ["delay_ms"]),
        "stiffness_n_per_m": axis(body.stiffness_n_per_m, ["stiffness_n_per_m"]),
        "gains": {g: axis(v, ["gains", g]) for g, v in body.gains.items()}, "duration_s": body.duration_s,
    }  # fmt: skip


def _invalid(loc: list, msg: str, value: Any) -> RequestValidationError:
    return RequestValidationError(
        [{"type": "value_error", "loc": ["body", *loc], "msg": msg, "input": value}]
    )


@router.post(
    "",
    response_model=MapPublic,
    status_code=status.HTTP_202_ACCEPTED,
    responses={429: {"description": "Too many maps queued."}},
    summary="Start a stability map",
)
def create_map(body: MapCreate, request: Request, response: Response) -> dict:
    """Queued and run in its own process group (a local Dask cluster); poll ``GET /api/maps/{id}``."""
    from console.sim.maps import MapError

    spec = grid_json(body)
    try:
        job = _maps(request).submit(spec, force=body.force)
    except MapError as exc:
        field = str(exc).split(":", 1)[0]
        loc = [field] if field in MapCreate.model_fields else []
        raise _invalid(loc, str(exc), spec.get(field)) from None
    except QueueFull as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc)) from exc
    response.headers["Location"] = f"/api/maps/{job['id']}"
    return job


@router.get("", response_model=MapsPublic, summary="Maps, newest first")
def list_maps(request: Request) -> MapsPublic:
    maps = _maps(request).list()
    return MapsPublic(data=maps, count=len(maps))  # type: ignore[arg-type]


@router.get(
    "/{map_id}", response_model=MapPublic, responses=_NOT_FOUND, summary="Status and progress of a map"
)
def read_map(map_id: str, request: Request) -> dict:
    job = _maps(request).get(map_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no map {map_id!r}")
    return job


@router.delete("/{map_id}", response_model=MapPublic, responses=_NOT_FOUND, summary="Stop a map")
def cancel_map(map_id: str, request: Request) -> dict:
    """Ends a queued or running map; the store keeps the chunks it finished."""
    job = _maps(request).cancel(map_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no map {map_id!r}")
    return job


@router.get(
    "/{map_id}/plot.png",
    response_class=FileResponse,
    responses={**_NOT_FOUND, 200: {"content": {"image/png": {}}}, 409: {"description": "Not finished yet."}},
    summary="A picture of a finished map",
)
def map_plot(
    map_id: str,
    request: Request,
    metric: Annotated[str, Query(description=f"One of: {', '.join(PLOTS)}.")] = "overview",
) -> FileResponse:
    if metric not in PLOTS:
        raise _invalid_query("metric", f"unknown plot {metric!r}; one of: {', '.join(PLOTS)}", metric)
    folder = _maps(request).folder(map_id)
    if folder is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no map {map_id!r}")
    path = folder / "plots" / f"{metric}.png"
    if not path.is_file():
        raise HTTPException(
            status.HTTP_409_CONFLICT, detail=f"map {map_id} has no pictures yet (not finished)"
        )
    return FileResponse(path, media_type="image/png")


def _invalid_query(name: str, msg: str, value: Any) -> RequestValidationError:
    return RequestValidationError(
        [{"type": "value_error", "loc": ["query", name], "msg": msg, "input": value}]
    )


@router.get(
    "/{map_id}/data",
    response_class=FileResponse,
    responses={
        **_NOT_FOUND,
        200: {"content": {"application/zip": {}}},
        409: {"description": "No cells yet."},
    },
    summary="A map's dataset (the Zarr store, zipped)",
)
def map_data(map_id: str, request: Request) -> FileResponse:
    maps = _maps(request)
    if maps.folder(map_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no map {map_id!r}")
    archive = maps.data_archive(map_id)
    if archive is None:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=f"map {map_id} has no cells yet")
    return FileResponse(archive, media_type="application/zip", filename=f"map-{map_id}.zarr.zip")
