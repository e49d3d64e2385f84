"""``/api/recordings``: the session recordings on disk: list, download, delete.

The recordings directory and the running session's recorder are read from ``app.state.recordings_dir``
and ``app.state.recorder`` (either may be absent: no directory lists nothing). An id is a recording's file
name; the path pattern refuses anything else (422) before the file system is touched, and
:func:`console.record.store.resolve` checks again that the file lies in the directory. Recording itself is
switched with ``PATCH /api/config {"recording": false}``.
"""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field

from console.record import store

router = APIRouter(prefix="/recordings", tags=["recordings"])

RecordingId = Annotated[
    str,
    Path(
        pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,190}\.mcap$",
        max_length=196,
        description="A recording's file name, as listed (e.g. session-20250101T120000Z.mcap).",
    ),
]


class RecordingPublic(BaseModel):
    id: str = Field(description="file name; the id in the other endpoints")
    size_bytes: int
    modified: str = Field(description="last write, ISO 8601 (UTC)")
    complete: bool = Field(description="closed cleanly (summary and footer written)")
    active: bool = Field(description="being written by the running session")


class RecorderPublic(BaseModel):
    id: str | None = Field(description="the file this session records into")
    active: bool
    recording: bool = Field(description="writing now (the live config's recording flag is on)")
    rows: int = Field(description="1 kHz samples written")
    duration_s: float
    size_bytes: int
    dropped_rows: int = Field(description="samples lost after an error")
    gaps: int = Field(description="jumps in the loop time between chunks (samples the loop did not deliver)")
    backlog_s: float = Field(0.0, description="session time handed over and not yet written (s)")
    falling_behind: bool = Field(False, description="the backlog is over 2 s: a slow disk or a busy host")
    error: str | None = Field(description="why recording stopped, if it did")


class RecordingsPublic(BaseModel):
    data: list[RecordingPublic]
    count: int
    recorder: RecorderPublic | None = Field(
        description="the running session's recorder (null: not recording)"
    )


_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "No such recording."}}


async def get_recordings_dir(request: Request) -> FsPath | None:
    value = getattr(request.app.state, "recordings_dir", None)
    return None if value is None else FsPath(value)


async def get_recorder(request: Request) -> Any:
    return getattr(request.app.state, "recorder", None)


RecordingsDirDep = Annotated[FsPath | None, Depends(get_recordings_dir)]
RecorderDep = Annotated[Any, Depends(get_recorder)]


def _active_id(recorder) -> str | None:
    return (
        getattr(recorder, "id", None) if recorder is not None and getattr(recorder, "active", False) else None
    )


def _file(directory: FsPath | None, rec_id: str) -> FsPath:
    if directory is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail="recording is not set up in this console")
    try:
        return store.resolve(directory, rec_id)
    except (store.BadRecordingId, store.UnknownRecording) as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=str(exc)) from None


@router.get("", response_model=RecordingsPublic, summary="Recordings on disk, newest first")
def list_recordings(directory: RecordingsDirDep, recorder: RecorderDep) -> RecordingsPublic:
    data = [] if directory is None else store.list_recordings(directory, _active_id(recorder))
    rec = None
    if recorder is not None:
        s = recorder.status()
        rec = RecorderPublic(**{k: s[k] for k in RecorderPublic.model_fields})
    return RecordingsPublic(data=[RecordingPublic(**d) for d in data], count=len(data), recorder=rec)


@router.get(
    "/{rec_id}",
    response_class=FileResponse,
    summary="Download a recording (MCAP)",
    responses={
        200: {
            "description": "The MCAP file (opens in Foxglove, the mcap CLI, or `python -m console compare`).",
            "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
        },
        **_NOT_FOUND,
    },
)
def download_recording(rec_id: RecordingId, directory: RecordingsDirDep) -> FileResponse:
    path = _file(directory, rec_id)
    # The active recording downloads as far as it is flushed; the reader recovers such a file.
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


@router.delete(
    "/{rec_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="Delete a recording",
    responses={**_NOT_FOUND, 409: {"description": "The recording is being written by this session."}},
)
def delete_recording(rec_id: RecordingId, directory: RecordingsDirDep, recorder: RecorderDep) -> Response:
    _file(directory, rec_id)
    assert directory is not None  # else _file answered 404
    try:
        store.delete(directory, rec_id, _active_id(recorder))
    except store.RecordingBusy as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    except (store.UnknownRecording, FileNotFoundError):
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no recording {rec_id!r}") from None
    return Response(status_code=status.HTTP_204_NO_CONTENT)
