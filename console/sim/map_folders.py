"""A map's folder (``python -m console map`` run for the REST API, :mod:`console.api.maps`), as the API and
the browser's Maps panel read it: ``grid.json`` (what was asked), ``map.zarr`` (the cells, written chunk by
chunk: progress is read from it), ``plots/`` and ``summary.json`` (when it finished), ``log.txt`` (the
run's messages), ``state.json`` (the run's status and times, as the server that runs it keeps them). The
folder's name is the map's id.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

#: The pictures a finished map's folder has (``plots/NAME.png``; ``GET /api/maps/{id}/plot.png?metric=``).
PLOTS = ("overview", "growth_rate_per_s", "peak_force_n", "position_rms_m", "transparency_error", "zwidth")
#: A map id is lowercase hex (console.api.jobs.new_id): nothing else of the disk is reachable through one.
_ID_CHARS = set("0123456789abcdef")


def map_folder(directory: Path, map_id: str) -> Path | None:
    """The folder of map ``map_id`` under ``directory``, or None for an id that names none (or is none)."""
    if not map_id or set(map_id) - _ID_CHARS or len(map_id) > 32:
        return None
    folder = directory / map_id
    return folder if (folder / "grid.json").is_file() else None


def read_state(folder: Path) -> dict[str, Any]:
    try:
        state = json.loads((folder / "state.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return state if isinstance(state, dict) else {}


def write_state(folder: Path, state: dict[str, Any]) -> None:
    """``state.json`` replaced at once (a reader never sees half of it)."""
    tmp = folder / "state.json.tmp"
    tmp.write_text(json.dumps(state), encoding="utf-8")
    tmp.replace(folder / "state.json")


def map_folders(directory: Path) -> list[Path]:
    """The map folders under ``directory``, newest first."""
    if not directory.is_dir():
        return []
    folders = [p for p in directory.iterdir() if map_folder(directory, p.name) is not None]
    folders.sort(key=lambda p: (p / "grid.json").stat().st_mtime, reverse=True)
    return folders


def _cells_done(store: Path) -> int:
    """Cells the store marks computed (0 before it exists)."""
    if not (store / "computed" / ".zarray").is_file():
        return 0
    try:
        import zarr

        return int(np.asarray(zarr.open_array(str(store / "computed"), mode="r")[...]).sum())
    except Exception:  # a store being created right now: read again next time
        return 0


def describe(job_id: str, folder: Path, state: dict[str, Any] | None = None) -> dict[str, Any]:
    """The map's public form (``GET /api/maps/{id}``) from its folder and what this server knows of the run
    (``state``: status, times, error; by default the folder's ``state.json``); without either a folder is
    ``done`` with a summary, else ``stopped``."""
    state = state if state is not None else read_state(folder)
    grid = json.loads((folder / "grid.json").read_text(encoding="utf-8"))
    force = bool(grid.pop("force", False))
    summary = None
    if (folder / "summary.json").is_file():
        try:
            summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        except ValueError:
            summary = None
    total = state.get("cells_total")
    if total is None:
        from console.sim.maps import MapGrid

        total = MapGrid.from_json(grid, force=True).n_cells
    done = _cells_done(folder / "map.zarr")
    status = state.get("status") or ("done" if summary is not None else "stopped")
    base = f"/api/maps/{job_id}"
    return {
        "id": job_id, "status": status, "progress": done / total if total else 0.0, "cells_done": done,
        "cells_total": total, "grid": grid, "force": force, "created_s": state.get("created_s"),
        "started_s": state.get("started_s"), "finished_s": state.get("finished_s"),
        "error": state.get("error"), "resumed": bool(state.get("resumed", False)), "summary": summary,
        "plot_url": f"{base}/plot.png" if summary is not None else None,
        "data_url": f"{base}/data" if done else None,
    }  # fmt: skip
