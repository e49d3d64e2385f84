"""``/api/reconstructions``: the tissue surface from two laparoscope images, or from a synthetic scene.

``POST`` takes multipart/form-data (``image1``, ``image2`` and text fields) or JSON (a synthetic scene seen
by the robot-held scope). Whatever can be checked before the stereo runs is checked here, so bad input is
answered 413/415/422 with the reason and never becomes a job; the checks that decode images run in a
worker thread, the reconstruction in a worker process (:mod:`console.api.reconstructions`).
"""

from __future__ import annotations

import io
import json
import math
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ConfigDict, Field, Json, ValidationError
from starlette.datastructures import FormData, UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from console.api import schemas
from console.api.jobs import QueueFull
from console.api.reconstructions import NotReady, NotUsable, ReconstructionManager, decode_image
from console.api.snapshots import latest_snapshot

#: Largest image file accepted (bytes): a 4096x4096 PNG of tissue is ~15 MB.
MAX_IMAGE_BYTES = 20 * 2**20
#: Largest image side accepted (px), checked on the header before anything is decoded.
MAX_IMAGE_SIDE_PX = 4096
#: Largest text field (bytes): the JSON parameters are a few hundred.
MAX_FIELD_BYTES = 64 * 2**10
#: Largest request body: two images and the fields. Refused before it is parsed or spooled to disk.
MAX_BODY_BYTES = 2 * MAX_IMAGE_BYTES + 2**20
PATH = "/api/reconstructions"
IMAGES = ("image1", "image2")

router = APIRouter(prefix="/reconstructions", tags=["reconstructions"])


def upload_message(size: str) -> str:
    """What a 413 of this route says (console.api.bodylimit bounds the body)."""
    return (f"the upload is {size}; at most {MAX_BODY_BYTES / 2**20:.0f} MB (two images of at most "
            f"{MAX_IMAGE_BYTES / 2**20:.0f} MB and the fields)")  # fmt: skip


class UploadParams(BaseModel):
    """The text fields of an upload. Lax, unlike the JSON bodies: a form field is always text."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    fov_deg: float | None = Field(
        None, gt=1.0, lt=179.0, description="Diagonal field of view (report: 68); or intrinsics, not both."
    )
    intrinsics: Json[schemas.IntrinsicsIn] | None = Field(
        None, description='JSON {"K": 3x3, "width": W, "height": H}.'
    )
    intrinsics2: Json[schemas.IntrinsicsIn] | None = Field(
        None, description="A stereo rig's second camera, when not the first's (needs intrinsics and motion)."
    )
    motion: Json[schemas.MotionIn] | None = Field(
        None, description='JSON {"R": 3x3, "t_m": [x, y, z]}: X2 = R X1 + t (m). Omitted: estimated.'
    )
    baseline_m: float | None = Field(None, gt=0.0, le=0.1, description="Scales an estimated motion (m).")
    pose: Json[schemas.PoseIn] | None = Field(
        None, description='JSON {"T_fulcrum_cam": 4x4} or {"scope_joints": {...}}: camera 1 in the robot.'
    )
    depth_range_m: Json[Annotated[list[float], Field(min_length=2, max_length=2)]] | None = Field(
        None, description="JSON [near, far]: camera-1 depths to search (m)."
    )
    method: schemas.ReconstructionMethod = "sgbm"
    measure: schemas.CorrelationMeasure = "report"
    use_as_tissue: bool = Field(False, description="Make the surface the slave's tissue (needs pose, scale).")


def _upload_schema() -> dict[str, Any]:
    image = "Laparoscope image (PNG, JPEG, TIFF, ...), at most {} MB and {}x{} px; {}."
    props: dict[str, Any] = {
        name: {"type": "string", "format": "binary",
               "description": image.format(MAX_IMAGE_BYTES >> 20, MAX_IMAGE_SIDE_PX, MAX_IMAGE_SIDE_PX, what)}
        for name, what in zip(IMAGES, ("its camera is the output frame", "same size"), strict=True)
    }  # fmt: skip
    for name, f in UploadParams.model_fields.items():
        props[name] = {"type": "string", "description": f.description or ""}
    # Form fields are text: the number's range is said in words, as the server checks it.
    props["fov_deg"]["description"] += " A number between 1 and 179 (exclusive)."
    # The camera is given one way: the field of view or the intrinsics (both: 422, as the descriptions say).
    camera = [{"required": ["fov_deg"]}, {"required": ["intrinsics"]}]
    return {
        "type": "object", "required": list(IMAGES), "properties": props, "anyOf": camera,
        "dependentRequired": {"intrinsics2": ["intrinsics", "motion"]},
    }  # fmt: skip


def _inline(schema: dict[str, Any]) -> dict[str, Any]:
    """A pydantic JSON schema with its ``$defs`` substituted (the OpenAPI document cannot point into it)."""
    defs = schema.pop("$defs", {})

    def sub(node):
        if isinstance(node, dict):
            ref = node.get("$ref", "")
            if ref.startswith("#/$defs/"):
                return sub(defs[ref.rsplit("/", 1)[1]])
            return {k: sub(v) for k, v in node.items()}
        return [sub(v) for v in node] if isinstance(node, list) else node

    return sub(schema)


REQUEST_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {"schema": _upload_schema()},
        "application/json": {"schema": _inline(schemas.ReconstructionCreate.model_json_schema())},
    },
}


async def get_reconstructions(request: Request) -> ReconstructionManager:
    return request.app.state.reconstructions


ReconstructionsDep = Annotated[ReconstructionManager, Depends(get_reconstructions)]
ReconstructionId = Annotated[str, Path(max_length=64, description="The id POST answered with.")]


def invalid(field: str, msg: str, kind: str = "value_error") -> RequestValidationError:
    """A 422 in FastAPI's own shape, ``field`` dotted (``pose.T_fulcrum_cam``)."""
    return RequestValidationError(
        [{"type": kind, "loc": ["body", *filter(None, field.split("."))], "msg": msg}]
    )


def too_large(msg: str) -> HTTPException:
    return HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, detail=msg)


def parse(model: type[BaseModel], data: Any) -> Any:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False, include_context=False)
        raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]} for e in errors]) from None


# -- checks -----------------------------------------------------------------------------------------------
def read_image(name: str, upload: UploadFile) -> tuple[bytes, np.ndarray]:
    """The bytes and BGR pixels of one upload; 413 over the limits (header first), 422 if unreadable."""
    from PIL import Image

    data = upload.file.read(MAX_IMAGE_BYTES + 1)
    label = f"{name} ({upload.filename or 'unnamed'})"
    if len(data) > MAX_IMAGE_BYTES:
        raise too_large(f"{label} is over {MAX_IMAGE_BYTES >> 20} MB; at most {MAX_IMAGE_BYTES >> 20} MB")
    if not data:
        raise invalid(name, f"{label} is empty")
    try:  # only the header: a small file can unpack into gigabytes of pixels
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
    except Image.DecompressionBombError:
        raise too_large(
            f"{label} has too many pixels; at most {MAX_IMAGE_SIDE_PX}x{MAX_IMAGE_SIDE_PX}"
        ) from None
    except Exception:  # PIL raises a zoo (OSError, SyntaxError, ValueError, ...)
        raise invalid(name, f"cannot read {label}: not an image file (PNG, JPEG, TIFF, BMP, WebP)") from None
    if max(w, h) > MAX_IMAGE_SIDE_PX:
        raise too_large(f"{label} is {w}x{h} px; at most {MAX_IMAGE_SIDE_PX}x{MAX_IMAGE_SIDE_PX}")
    img = decode_image(data)
    if img is None:
        raise invalid(name, f"cannot decode {label} ({w}x{h} px): corrupt or an unsupported encoding")
    return data, img


def check_upload(form: FormData) -> tuple[dict[str, Any], dict[str, Any]]:
    """The worker's spec and the public parameters of an upload, or the first reason it cannot be used."""
    from console import vision
    from console.vision.dense import check_motion
    from console.vision.pose import is_rotation

    files: dict[str, UploadFile] = {}
    fields: dict[str, str] = {}
    for key, value in form.multi_items():
        if key in files or key in fields:
            raise invalid(key, f"{key} is given twice")
        if isinstance(value, UploadFile) != (key in IMAGES):
            raise invalid(key, f"{key} must be {'an uploaded file' if key in IMAGES else 'a text field'}")
        if isinstance(value, UploadFile):
            files[key] = value
        elif value != "":  # an empty form input means "not given"
            fields[key] = value
    p = parse(UploadParams, fields)
    for name in IMAGES:
        if name not in files:
            raise invalid(name, f"{name} is missing: upload both images as files (image1, image2)", "missing")
    (data1, img1), (data2, img2) = (read_image(n, files[n]) for n in IMAGES)
    h, w = img1.shape[:2]
    if img2.shape != img1.shape:
        raise invalid("image2", f"the images differ in size: {w}x{h} and {img2.shape[1]}x{img2.shape[0]}")

    if p.fov_deg is not None and p.intrinsics is not None:
        raise invalid("fov_deg", "give the camera as fov_deg or as intrinsics, not both")
    if p.fov_deg is None and p.intrinsics is None:
        raise invalid("fov_deg", "give the camera: fov_deg (diagonal field of view, e.g. 68) or intrinsics")
    if p.intrinsics is not None:
        intr = _intrinsics("intrinsics", p.intrinsics, (w, h))
    else:
        intr = vision.intrinsics_from_fov_image(img1, math.radians(p.fov_deg))

    intr2 = _second_camera(p, (w, h))
    motion = None
    if p.motion is not None:
        try:
            motion = vision.Motion(np.array(p.motion.R), np.array(p.motion.t_m))
            check_motion(motion)  # no baseline (pure rotation) or a baseline along the optical axis
        except ValueError as exc:
            raise invalid("motion", str(exc)) from None
        if p.baseline_m is not None:
            raise invalid("baseline_m", "baseline_m scales an estimated motion: scale the given motion")

    T, pose_source = None, None
    if p.pose is not None and p.pose.T_fulcrum_cam is not None:
        T, pose_source = np.array(p.pose.T_fulcrum_cam), "T_fulcrum_cam"
        if not (is_rotation(T[:3, :3], tol=1e-4) and np.allclose(T[3], [0, 0, 0, 1])):
            raise invalid("pose.T_fulcrum_cam", "not rigid: need a rotation (det 1) and last row 0 0 0 1")
    elif p.pose is not None:
        holder, pose_source = (
            vision.ScopeHolder(lens_angle_rad=math.radians(p.pose.lens_angle_deg)),
            "scope_joints",
        )
        try:
            T = holder.T_fulcrum_cam(vision.ScopeJoints(**p.pose.scope_joints.model_dump()))
        except ValueError as exc:
            raise invalid("pose.scope_joints", str(exc)) from None

    if p.use_as_tissue and T is None:
        raise invalid("use_as_tissue", "the tissue must be registered in the robot frame: give pose")
    if p.use_as_tissue and motion is None and p.baseline_m is None:
        raise invalid("use_as_tissue", "the tissue must be metric: give motion (the scope's) or baseline_m")
    if p.depth_range_m is not None and not 0 < p.depth_range_m[0] < p.depth_range_m[1]:
        raise invalid("depth_range_m", f"need 0 < near < far, got {p.depth_range_m}")
    for name, img in (("image1", img1), ("image2", img2)):
        _check_texture(name, img, intr)

    spec = {
        "source": "upload", "image1": data1, "image2": data2, "intrinsics": intr.to_json(),
        "intrinsics2": None if intr2 is None else intr2.to_json(),
        "motion": None if motion is None else motion.to_json(), "baseline_m": p.baseline_m,
        "T_fulcrum_cam": None if T is None else T.tolist(), "pose_source": pose_source,
        "method": p.method, "measure": p.measure, "depth_range_m": p.depth_range_m,
        "use_as_tissue": p.use_as_tissue,
    }  # fmt: skip
    params = {
        "method": p.method, "measure": p.measure, "use_as_tissue": p.use_as_tissue, "size_px": [w, h],
        "images": {n: {"filename": files[n].filename, "size_bytes": len(d)}
                   for n, d in (("image1", data1), ("image2", data2))},
        "fov_deg": p.fov_deg, "intrinsics": intr.to_json(), "intrinsics2": spec["intrinsics2"],
        "motion": spec["motion"],
        "baseline_m": p.baseline_m, "depth_range_m": p.depth_range_m, "pose_source": pose_source,
    }  # fmt: skip
    return spec, params


def _second_camera(p: UploadParams, size: tuple[int, int]):
    """A stereo rig's second camera (None: the same camera moved), checked like the first."""
    if p.intrinsics2 is None:
        return None
    if p.intrinsics is None or p.motion is None:
        raise invalid("intrinsics2", "a second camera needs the first's intrinsics and the motion to it")
    return _intrinsics("intrinsics2", p.intrinsics2, size)


def _intrinsics(field: str, given, size: tuple[int, int]):
    """The camera of an upload's ``field``, for images of ``size`` (else the 422 naming the field)."""
    from console import vision

    try:
        intr = vision.Intrinsics.from_json(given.model_dump(exclude_none=True))
    except vision.ReconstructionError as exc:
        raise invalid(field, str(exc)) from None
    if intr.size != size:
        raise invalid(field, "for {}x{} px, but the images are {}x{}".format(*intr.size, *size))
    return intr


def _check_texture(name: str, img: np.ndarray, intr) -> None:
    """The pipeline's own texture test (it refuses the same image), answered before a job exists."""
    from console.vision import dense
    from console.vision.pipeline import MIN_TEXTURED_FRACTION

    fov = intr.fov_mask()
    frac = float((dense.texture_mask(dense.to_gray(img)) & fov).sum()) / max(int(fov.sum()), 1)
    if frac < MIN_TEXTURED_FRACTION:
        raise invalid(name, (
            f"no texture: only {100 * frac:.1f} % of {name} has texture to match (need >= "
            f"{100 * MIN_TEXTURED_FRACTION:.0f} %); the surface would be a guess"
        ))  # fmt: skip


def synthetic_job(
    body: schemas.ReconstructionCreate, jobs: ReconstructionManager, tissue: dict[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The worker's spec and the public parameters of a synthetic scene; the "tissue" scene renders
    ``tissue`` (a snapshot's, by default the manager's loop's now; a 422 when it cannot be rendered)."""
    s = body.synthetic
    common = {"method": body.method, "measure": body.measure, "use_as_tissue": body.use_as_tissue}
    spec = {"source": "synthetic", "seed": s.seed, "size": list(s.size), "baseline_m": s.baseline_m}
    spec["scene"] = s.scene
    if s.scene == "tissue":
        try:
            spec["tissue"] = jobs.current_tissue(tissue)
        except ValueError as exc:
            raise invalid("synthetic.scene", str(exc)) from None
    return {**spec, **common, "depth_range_m": None}, {"synthetic": s.model_dump(), **common}


async def json_body(request: Request) -> Any:
    """The request's JSON, or the 422 of a body that is not JSON."""
    body = await request.body()
    try:
        return json.loads(body)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise invalid("", f"the body is not JSON: {exc}", "json_invalid") from None


async def read_form(request: Request, max_files: int = len(IMAGES), max_fields: int = 16) -> FormData:
    """The request's multipart form (fields up to MAX_FIELD_BYTES each), or the 422 of an unreadable one."""
    try:
        return await request.form(max_files=max_files, max_fields=max_fields, max_part_size=MAX_FIELD_BYTES)
    except (
        StarletteHTTPException
    ) as exc:  # starlette's 400 for malformed multipart, too many parts, a huge field
        raise invalid("", f"unreadable multipart body: {exc.detail}", "multipart_invalid") from None


def with_links(job: dict[str, Any]) -> dict[str, Any]:
    for key, name in (("mesh", "mesh.ply"), ("depth", "depth.npy")):
        if job.get(key):
            job[key] = {**job[key], "url": f"{PATH}/{job['id']}/{name}"}
    return job


# -- routes -----------------------------------------------------------------------------------------------
@router.post(
    "",
    response_model=schemas.ReconstructionPublic,
    status_code=status.HTTP_202_ACCEPTED,
    summary="Reconstruct a surface from two images, or from a synthetic scene",
    openapi_extra={"requestBody": REQUEST_BODY},
    responses={
        413: {"description": "An image or the whole upload is too large (bytes or pixels)."},
        415: {"description": "Neither multipart/form-data nor application/json."},
        422: {"description": "Unusable input: the field and the reason."},
        429: {"description": "Too many reconstructions waiting."},
    },
)
async def create_reconstruction(request: Request, jobs: ReconstructionsDep, response: Response) -> Any:
    """Queued and run in a background worker; poll ``GET /api/reconstructions/{id}``.

    Upload (multipart/form-data): ``image1``, ``image2`` and the text fields below; or JSON
    ``{"synthetic": {"seed": 0, "size": [640, 480]}}``: a tissue scene rendered by the robot-held scope,
    with its motion and pose from the holder's kinematics; by default (``"scene": "tissue"``) the slave's
    current tissue seen from the scope's default pose, so the surface lands on it. The result is shown in
    the 3D scene when it is registered (a pose) and metric (a motion or ``baseline_m``); ``use_as_tissue``
    makes it, decimated, the surface the slave touches.
    """
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    try:
        if media == "application/json":
            body = parse(schemas.ReconstructionCreate, await json_body(request))
            tissue = latest_snapshot(request.app.state.loop).get("tissue") or {}
            spec, params = await run_in_threadpool(synthetic_job, body, jobs, tissue)
        elif media == "multipart/form-data":
            form = await read_form(request)
            try:
                spec, params = await run_in_threadpool(check_upload, form)
            finally:
                await form.close()
        else:
            raise HTTPException(
                status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                detail="send multipart/form-data (image1, image2, fields) or application/json ({synthetic})",
            )
    except ClientDisconnect:  # UploadLimit has answered 413 already (or the client went away)
        return Response(status_code=status.HTTP_413_CONTENT_TOO_LARGE)
    try:
        job = jobs.submit(spec["source"], spec, params)
    except QueueFull as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc)) from exc
    response.headers["Location"] = f"{PATH}/{job['id']}"
    return with_links(job)


@router.get("", response_model=schemas.ReconstructionsPublic, summary="Reconstructions, newest first")
def list_reconstructions(jobs: ReconstructionsDep) -> schemas.ReconstructionsPublic:
    data = [with_links(job) for job in jobs.list()]
    return schemas.ReconstructionsPublic(data=data, count=len(data))


_NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"description": "No such reconstruction (or forgotten: history is bounded)."}
}


@router.get(
    "/{rec_id}",
    response_model=schemas.ReconstructionPublic,
    responses=_NOT_FOUND,
    summary="Status, progress and statistics of one reconstruction",
)
def read_reconstruction(rec_id: ReconstructionId, jobs: ReconstructionsDep) -> Any:
    job = jobs.get(rec_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no reconstruction {rec_id!r}")
    return with_links(job)


def _download(jobs: ReconstructionManager, rec_id: str, name: str) -> Response:
    try:
        data = jobs.download(rec_id, name)
    except NotReady as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    if data is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no reconstruction {rec_id!r}")
    disposition = f'attachment; filename="reconstruction-{rec_id}-{name}"'
    return Response(data, media_type="application/octet-stream", headers={"Content-Disposition": disposition})


def _file_responses(what: str) -> dict:
    content = {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}
    return {
        200: {"description": what, "content": content},
        409: {"description": "Not done (queued, running or failed)."},
        **_NOT_FOUND,
    }


@router.get(
    "/{rec_id}/mesh.ply",
    response_class=Response,
    responses=_file_responses("Binary PLY, vertex colours, in the frame of ``mesh.frame`` (metres)."),
    summary="Download the surface mesh (PLY)",
)
def download_mesh(rec_id: ReconstructionId, jobs: ReconstructionsDep) -> Response:
    return _download(jobs, rec_id, "mesh.ply")


@router.get(
    "/{rec_id}/depth.npy",
    response_class=Response,
    responses=_file_responses("float32 (H, W) camera-1 z (``stats.depth.unit``), NaN where invalid."),
    summary="Download the depth map (NumPy .npy)",
)
def download_depth(rec_id: ReconstructionId, jobs: ReconstructionsDep) -> Response:
    return _download(jobs, rec_id, "depth.npy")


@router.post(
    "/{rec_id}/tissue",
    response_model=schemas.ReconstructionPublic,
    responses={**_NOT_FOUND, 409: {"description": "Not done, not registered or not metric, or refused."}},
    summary="Make a finished surface the slave's tissue",
)
async def use_as_tissue(rec_id: ReconstructionId, jobs: ReconstructionsDep) -> Any:
    """The surface (decimated, as ``use_as_tissue`` at submission would) becomes the tissue the slave
    touches; ``tissue`` in the answer says so. ``POST /api/tissue/default`` restores the default one."""
    try:
        job = await run_in_threadpool(jobs.use_as_tissue, rec_id)
    except (NotReady, NotUsable) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no reconstruction {rec_id!r}")
    return with_links(job)
