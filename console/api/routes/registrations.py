"""``/api/registrations``: a preoperative model registered onto a reconstructed surface ("X-ray eyes").

``POST`` takes JSON (a synthetic scene, optionally onto a reconstruction) or multipart/form-data (a model
file and a reconstruction's id). The model is read and checked here (an empty mesh, a file that is not a
mesh, NaN vertices: 422; over the size limit: 413), the reconstruction looked up, so bad input never becomes
a job; the registration runs in the manager's worker thread (:mod:`console.api.registrations`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path as FilePath
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field, Json
from starlette.datastructures import FormData, UploadFile
from starlette.requests import ClientDisconnect

from console.api.jobs import QueueFull
from console.api.reconstructions import ReconstructionManager
from console.api.registrations import RegistrationManager
from console.api.routes.reconstructions import get_reconstructions, invalid, json_body, parse, read_form

#: Largest model file accepted (bytes): a 100 k-triangle binary STL of a liver and its vessels is ~5 MB.
MAX_MODEL_BYTES = 32 * 2**20
#: Largest request body: the model and the fields. Refused before it is parsed or spooled to disk.
MAX_BODY_BYTES = MAX_MODEL_BYTES + 2**20
PATH = "/api/registrations"

router = APIRouter(prefix="/registrations", tags=["registrations"])


def upload_message(size: str) -> str:
    """What a 413 of this route says (console.api.bodylimit bounds the body)."""
    return f"the upload is {size}; at most {MAX_BODY_BYTES / 2**20:.0f} MB (a model of at most " \
           f"{MAX_MODEL_BYTES / 2**20:.0f} MB and the fields)"  # fmt: skip


class SyntheticScene(BaseModel):
    """A generated liver-like model with a tumour and a vessel, placed in the patient with a known pose."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: Literal["synthetic"] = "synthetic"
    seed: int = Field(0, ge=0, le=2**31 - 1)
    offset_mm: float = Field(20.0, ge=0.0, le=100.0, description="The true pose's translation from identity.")
    offset_deg: float = Field(15.0, ge=0.0, le=180.0, description="... and its rotation.")
    deformation_mm: float = Field(0.0, ge=0.0, le=10.0, description="A smooth deformation's amplitude.")
    noise_mm: float = Field(0.5, ge=0.0, le=5.0, description="The generated surface's noise per axis.")
    placement: Literal["tissue", "origin"] = Field(
        "tissue", description="tissue: the organ under the console's tissue, its seen side up toward the "
        "fulcrum (where the scope looks); origin: centred on the fulcrum frame's origin, as the Python "
        "console.vision.preop.synthetic_scene makes it.",
    )  # fmt: skip


class RegistrationCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    scene: SyntheticScene | None = Field(None, description="A synthetic scene, or upload a model file.")
    reconstruction: str | None = Field(
        None, max_length=64,
        description="The id of a done /api/reconstructions job whose surface is the target; a synthetic "
        "scene's own generated surface when omitted (a model file needs one).",
    )  # fmt: skip
    init: Literal["global", "identity"] = Field(
        "global", description="global: FPFH + RANSAC, then ICP; identity: ICP from the model's own frame."
    )
    nonrigid: bool = Field(False, description="Add a smooth non-rigid field after the rigid result.")


class UploadFields(RegistrationCreate):
    """The text fields of a multipart upload (``scene`` as JSON text)."""

    scene: Json[SyntheticScene] | None = None  # type: ignore[assignment]
    unit: Literal["auto", "m", "mm"] = Field("auto", description="The model file's unit (auto: mm if > 3 m).")


class RegistrationPublic(BaseModel):
    model_config = ConfigDict(extra="allow")

    id: str
    status: Literal["queued", "running", "done", "failed"]
    progress: float
    stage: str | None = None
    created_s: float
    started_s: float | None = None
    finished_s: float | None = None
    error: str | None = None
    T_patient_model: list[list[float]] | None = Field(None, description="4x4, model -> patient (fulcrum).")
    fitness: float | None = Field(None, description="Share of the surface within 3 mm of the model.")
    inlier_rmse_mm: float | None = None
    tre_mm: float | None = Field(None, description="Largest target registration error, when truth is known.")
    succeeded: bool | None = None
    reason: str | None = None
    overlay: dict[str, Any] | None = Field(None, description="Whether the overlay is drawn, and its name.")
    params: dict[str, Any]
    details: dict[str, Any] | None = Field(None, description="Per-target TRE, timing, non-rigid results.")


async def get_registrations(request: Request) -> RegistrationManager:
    return request.app.state.registrations


RegistrationsDep = Annotated[RegistrationManager, Depends(get_registrations)]
ReconstructionsDep = Annotated[ReconstructionManager, Depends(get_reconstructions)]
RegistrationId = Annotated[str, Path(max_length=64, description="The id POST answered with.")]


def _surface(reconstructions: ReconstructionManager, rec_id: str) -> np.ndarray:
    job = reconstructions.get(rec_id)
    if job is None:
        raise invalid("reconstruction", f"no reconstruction {rec_id!r} (GET /api/reconstructions lists them)")
    if job["status"] != "done":
        raise invalid("reconstruction", f"reconstruction {rec_id} is {job['status']}; wait until it is done")
    surface = reconstructions.surface(rec_id)
    if surface is None:
        raise invalid("reconstruction", f"reconstruction {rec_id} has no surface in the robot frame (give it "
                      "a pose and a scale)")  # fmt: skip
    return np.asarray(surface[0], float)


def _job(body: RegistrationCreate, model, reconstructions: ReconstructionManager, source: dict):
    """The worker's spec and the public parameters, or the 422 of the first field that cannot be used."""
    spec: dict[str, Any] = {"init": body.init, "nonrigid": body.nonrigid}
    if body.reconstruction is not None:
        spec["points_m"] = _surface(reconstructions, body.reconstruction)
    if model is not None:
        if body.reconstruction is None:
            raise invalid("reconstruction", "a model file needs a reconstruction to register onto", "missing")
        spec["model"] = model
    else:
        assert body.scene is not None
        spec["scene"] = body.scene.model_dump(exclude={"name"})
    params = {"init": body.init, "nonrigid": body.nonrigid, "reconstruction": body.reconstruction, **source}
    return spec, params


def _load(upload: UploadFile, unit: str):
    """The uploaded model (any format trimesh reads, by the file name's extension), or 413/422."""
    import trimesh

    from console.vision.preop import load_model

    data = upload.file.read(MAX_MODEL_BYTES + 1)
    if len(data) > MAX_MODEL_BYTES:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                            detail=f"the model is over {MAX_MODEL_BYTES >> 20} MB")  # fmt: skip
    suffix = FilePath(upload.filename or "").suffix.lower().lstrip(".")
    if suffix not in trimesh.available_formats():
        raise invalid("model", f"the model's file name needs a mesh extension (stl, ply, obj, glb, ...), "
                      f"got {upload.filename!r}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        path = FilePath(tmp) / f"model.{suffix}"
        path.write_bytes(data)
        try:
            model = load_model(path, unit=unit)
        except ValueError as exc:
            raise invalid("model", str(exc).replace(str(path), upload.filename or "the model")) from None
    return model, {"model": {"filename": upload.filename, "size_bytes": len(data)}}


def check_upload(form: FormData, reconstructions: ReconstructionManager):
    fields: dict[str, str] = {}
    upload: UploadFile | None = None
    for key, value in form.multi_items():
        if key in fields or (key == "model" and upload is not None):
            raise invalid(key, f"{key} is given twice")
        if isinstance(value, UploadFile) != (key == "model"):
            raise invalid(key, f"{key} must be {'an uploaded file' if key == 'model' else 'a text field'}")
        if isinstance(value, UploadFile):
            upload = value
        elif value != "":
            fields[key] = value
    body = parse(UploadFields, fields)
    if (upload is None) == (body.scene is None):
        raise invalid("model", "give a model file (model) or a synthetic scene (scene), one of them",
                      "missing")  # fmt: skip
    if upload is None:
        assert body.scene is not None
        return _job(body, None, reconstructions, {"scene": body.scene.model_dump()})
    model, source = _load(upload, body.unit)
    return _job(body, model, reconstructions, source)


def check_json(data: Any, reconstructions: ReconstructionManager):
    body = parse(RegistrationCreate, data)
    if body.scene is None:
        raise invalid("scene", "JSON takes a synthetic scene; upload a model file as multipart", "missing")
    return _job(body, None, reconstructions, {"scene": body.scene.model_dump()})


_MULTIPART = {
    "type": "object",
    "properties": {
        "model": {"type": "string", "format": "binary",
                  "description": f"A mesh file (STL, PLY, OBJ, GLB, ...), at most {MAX_MODEL_BYTES >> 20} "
                  "MB: the largest mesh is the organ's surface, the others its targets."},
        **{name: {"type": "string", "description": f.description or ""}
           for name, f in UploadFields.model_fields.items()},
    },
}  # fmt: skip
REQUEST_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {"schema": _MULTIPART},
        "application/json": {"schema": {"$ref": "#/components/schemas/RegistrationCreate"}},
    },
}


@router.post(
    "",
    response_model=RegistrationPublic,
    status_code=status.HTTP_202_ACCEPTED,
    summary="Register a preoperative model onto a reconstructed surface",
    openapi_extra={"requestBody": REQUEST_BODY},
    responses={
        413: {"description": "The model file or the whole upload is over the limit."},
        415: {"description": "Neither multipart/form-data nor application/json."},
        422: {"description": "Unusable input (an empty mesh, not a mesh, NaN vertices, an unknown "
              "reconstruction): the field and the reason."},
        429: {"description": "Too many registrations waiting."},
    },
)  # fmt: skip
async def create_registration(
    request: Request, jobs: RegistrationsDep, reconstructions: ReconstructionsDep, response: Response
) -> Any:
    """Queued and run in a worker thread; poll ``GET /api/registrations/{id}``. A registration that succeeds
    draws its internal structures (translucent) in the 3D scene, and ``GET /api/state`` lists the overlay."""
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    try:
        if media == "application/json":
            data = await json_body(request)
            spec, params = await run_in_threadpool(check_json, data, reconstructions)
        elif media == "multipart/form-data":
            form = await read_form(request, max_files=1, max_fields=8)
            try:
                spec, params = await run_in_threadpool(check_upload, form, reconstructions)
            finally:
                await form.close()
        else:
            raise HTTPException(
                status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                detail="send multipart/form-data (model, fields) or JSON ({scene})",
            )
    except ClientDisconnect:  # BodyLimit has answered 413 already (or the client went away)
        return Response(status_code=status.HTTP_413_CONTENT_TOO_LARGE)
    try:
        job = jobs.submit(spec, params)
    except QueueFull as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc)) from exc
    response.headers["Location"] = f"{PATH}/{job['id']}"
    return job


@router.get("", summary="Registrations, newest first")
def list_registrations(jobs: RegistrationsDep) -> dict[str, Any]:
    data = jobs.list()
    return {"data": data, "count": len(data)}


_NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"description": "No such registration (or forgotten: history is bounded)."}
}


@router.get("/{reg_id}", response_model=RegistrationPublic, responses=_NOT_FOUND,
            summary="Status, progress, pose and residuals of one registration")  # fmt: skip
def read_registration(reg_id: RegistrationId, jobs: RegistrationsDep) -> Any:
    job = jobs.get(reg_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no registration {reg_id!r}")
    return job


@router.delete("/{reg_id}", response_model=RegistrationPublic, responses=_NOT_FOUND,
               summary="Forget a registration and remove its overlay")  # fmt: skip
def delete_registration(reg_id: RegistrationId, jobs: RegistrationsDep) -> Any:
    job = jobs.delete(reg_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no registration {reg_id!r}")
    return job
