"""The recordings directory: list, find and delete recordings by id (their file name), safely.

An id is a plain file name ending in ``.mcap`` (letters, digits, ``.``, ``_``, ``-``); anything else (a
path, ``..``, a hidden file) is refused before the file system is touched, and the resolved path must still
lie directly in the directory, so no id reaches a file outside it.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime
from pathlib import Path

from console.record.reader import _MAGIC

ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,190}\.mcap")


class BadRecordingId(ValueError):
    """Not a recording id (a path, a hidden name, the wrong extension)."""


class UnknownRecording(LookupError):
    """A valid id that names no recording in the directory."""


class RecordingBusy(RuntimeError):
    """The recording is being written by the running session."""


def check_id(rec_id: str) -> str:
    if not isinstance(rec_id, str) or not ID_PATTERN.fullmatch(rec_id) or ".." in rec_id:
        raise BadRecordingId(f"{rec_id!r} is not a recording id (a file name like session-...mcap)")
    return rec_id


def resolve(directory: str | Path, rec_id: str) -> Path:
    """The file of recording ``rec_id`` in ``directory``; raises BadRecordingId or UnknownRecording."""
    check_id(rec_id)
    root = Path(directory).resolve()
    path = (root / rec_id).resolve()
    if path.parent != root:  # a symlink pointing elsewhere
        raise BadRecordingId(f"{rec_id!r} does not lie in the recordings directory")
    if not path.is_file():
        raise UnknownRecording(f"no recording {rec_id!r}")
    return path


def _complete(path: Path) -> bool:
    """Closed cleanly: the file ends with MCAP's closing magic (its footer and summary were written)."""
    try:
        with open(path, "rb") as f:
            f.seek(-len(_MAGIC), 2)
            return f.read() == _MAGIC and f.tell() > 2 * len(_MAGIC)
    except OSError:
        return False


def info(path: Path, active_id: str | None = None) -> dict:
    st = path.stat()
    return {
        "id": path.name,
        "size_bytes": st.st_size,
        "modified": datetime.fromtimestamp(st.st_mtime, UTC).isoformat(),
        "complete": _complete(path),
        "active": path.name == active_id,
    }


def list_recordings(directory: str | Path, active_id: str | None = None) -> list[dict]:
    """Every recording in ``directory``, newest first (an absent directory has none)."""
    root = Path(directory)
    if not root.is_dir():
        return []
    out = []
    for path in root.iterdir():
        if ID_PATTERN.fullmatch(path.name) and path.is_file():
            try:
                out.append(info(path, active_id))
            except OSError:
                continue  # deleted meanwhile
    out.sort(key=lambda r: (r["modified"], r["id"]), reverse=True)
    return out


def delete(directory: str | Path, rec_id: str, active_id: str | None = None) -> None:
    path = resolve(directory, rec_id)
    if rec_id == active_id:
        raise RecordingBusy(f"{rec_id!r} is being recorded: stop recording first")
    path.unlink()
