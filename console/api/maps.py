"""Stability maps for the REST API: one map at a time, each run by ``python -m console map`` in its own niced
process group, its store, plots and summary kept in a folder of the maps directory
(:mod:`console.sim.map_folders`), which is the job's record: a server started again lists the maps of
earlier runs from their folders. Cancelling ends the whole process group, the local Dask cluster with it.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from console.api.jobs import QueueFull, new_id
from console.sim.map_folders import PLOTS, describe, map_folder, map_folders, read_state, write_state

__all__ = ["PLOTS", "MapManager", "default_workers"]

#: Maps waiting beyond this are refused (HTTP 429).
MAX_PENDING = 4
#: Maps run at this niceness, below the loop and the servers.
WORKER_NICE = 10


def default_workers() -> int:
    """Local cluster processes for a map run beside the console: every core but one (the loop's)."""
    return max(1, (os.cpu_count() or 1) - 1)


class MapManager:
    """Maps under ``directory`` (created on the first submission), each run by ``command`` (the map CLI of
    this interpreter; its options are appended) on ``workers`` local processes."""

    def __init__(
        self,
        directory: str | Path = "maps",
        *,
        workers: int | None = None,
        command: Sequence[str] | None = None,
    ):
        self.directory = Path(directory)
        self.workers = default_workers() if workers is None else workers
        self.command = list(command) if command is not None else [sys.executable, "-m", "console", "map"]
        self._lock = threading.Lock()
        self._pending: deque[str] = deque()
        self._running: tuple[str, subprocess.Popen] | None = None
        self._state: dict[str, dict[str, Any]] = {}  # id -> status, times, error (this server's jobs)
        self._closed = False
        self._thread: threading.Thread | None = None
        for folder in map_folders(self.directory):  # left queued or running by a server that is gone
            state = read_state(folder)
            if state.get("status") in ("queued", "running"):
                write_state(folder, {**state, "status": "stopped"})

    # submitting ---------------------------------------------------------------------------------------
    def submit(self, grid_json: dict[str, Any], *, force: bool = False) -> dict[str, Any]:
        """Queue a map of ``grid_json`` (checked: :class:`console.sim.maps.MapError` names the fault). The
        grid of a map that did not finish (stopped, cancelled, failed) resumes that map: same id, its store
        keeps the chunks it has (``resumed`` in the answer)."""
        from console.sim.maps import MapGrid

        grid = MapGrid.from_json(grid_json, force=force)
        with self._lock:
            if len(self._pending) >= MAX_PENDING:
                raise QueueFull(f"{len(self._pending)} maps are already queued (limit {MAX_PENDING})")
            job_id = self._unfinished(grid.key())
            resumed = job_id is not None
            if job_id is None:
                job_id = new_id()
                folder = self.directory / job_id
                folder.mkdir(parents=True)
                (folder / "grid.json").write_text(
                    json.dumps({**grid.to_json(), "force": force}), encoding="utf-8"
                )
            self._state[job_id] = {"status": "queued", "created_s": time.time(), "cells_total": grid.n_cells,
                                   "resumed": resumed}  # fmt: skip
            self._save(job_id)
            self._pending.append(job_id)
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._work, name="maps", daemon=True)
                self._thread.start()
        return self.get(job_id) or {}

    def _unfinished(self, key: str) -> str | None:
        """The id of a map of the grid ``key`` that did not finish, and is neither queued nor running (lock
        held)."""
        from console.sim.maps import MapError, MapGrid

        for folder in map_folders(self.directory):
            state = self._state.get(folder.name) or read_state(folder)
            if (
                state.get("status") not in ("stopped", "cancelled", "failed")
                or (folder / "summary.json").exists()
            ):
                continue
            try:
                spec = json.loads((folder / "grid.json").read_text(encoding="utf-8"))
                if MapGrid.from_json(spec, force=True).key() == key:
                    return folder.name
            except (OSError, ValueError, MapError):
                continue
        return None

    def cancel(self, job_id: str) -> dict[str, Any] | None:
        """End a queued or running map (the store keeps the finished chunks); None if unknown."""
        proc = None
        with self._lock:
            state = self._state.get(job_id)
            if state is None:
                return self.get(job_id)
            if job_id in self._pending:
                self._pending.remove(job_id)
                state.update(status="cancelled", finished_s=time.time())
                self._save(job_id)
            elif self._running is not None and self._running[0] == job_id:
                state["status"] = "cancelled"
                self._save(job_id)
                proc = self._running[1]
        if proc is not None:
            _end(proc)  # outside the lock: readers of the other maps do not wait for it
        return self.get(job_id)

    def process_group(self, job_id: str) -> int | None:
        """The process group of the map ``job_id`` while it runs (the CLI and its local cluster)."""
        with self._lock:
            running = self._running
        return running[1].pid if running is not None and running[0] == job_id else None

    def close(self, timeout_s: float = 5.0) -> None:
        """End the running map and drop the queued ones, all recorded as ``stopped``: submitting the same
        grid later resumes them."""
        with self._lock:
            self._closed = True
            for job_id in self._pending:
                self._state[job_id]["status"] = "stopped"
                self._save(job_id)
            self._pending.clear()
            running = self._running
            if running is not None:
                self._state[running[0]]["status"] = "stopped"
                self._save(running[0])
        if running is not None:
            _end(running[1])
        if self._thread is not None:
            self._thread.join(timeout_s)

    # reading ------------------------------------------------------------------------------------------
    def folder(self, job_id: str) -> Path | None:
        """The map's folder, or None for an id that names none (or is not an id)."""
        return map_folder(self.directory, job_id)

    def get(self, job_id: str) -> dict[str, Any] | None:
        folder = self.folder(job_id)
        if folder is None:
            return None
        with self._lock:
            state = dict(self._state.get(job_id, {}))
        return describe(job_id, folder, state or None)

    def list(self) -> list[dict[str, Any]]:
        """Every map in the directory, newest first."""
        return [m for m in (self.get(p.name) for p in map_folders(self.directory)) if m is not None]

    def data_archive(self, job_id: str) -> Path | None:
        """A zip of the map's Zarr store, or None. A finished map's zip is made once and kept beside the
        store; a map in progress is zipped afresh each time (the cells so far, ``computed`` marking them)."""
        folder = self.folder(job_id)
        if folder is None or not (folder / "map.zarr").is_dir():
            return None
        finished = (folder / "summary.json").is_file()
        archive = folder / ("map.zarr.zip" if finished else "map.partial.zarr.zip")
        if not finished or not archive.exists():
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                made = shutil.make_archive(str(Path(tmp) / "map.zarr"), "zip", folder, "map.zarr")
                os.replace(made, archive)
        return archive

    # running ------------------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._lock:
                if self._closed or not self._pending:
                    self._thread = None
                    return
                job_id = self._pending.popleft()
                state = self._state[job_id]
                state.update(status="running", started_s=time.time())
                self._save(job_id)
                folder = self.directory / job_id
                try:
                    proc = self._start(folder)
                except OSError as exc:
                    state.update(
                        status="failed", error=f"the map could not start: {exc}", finished_s=time.time()
                    )
                    self._save(job_id)
                    continue
                self._running = (job_id, proc)
            code = proc.wait()
            with self._lock:
                self._running = None
                state["finished_s"] = time.time()
                if state["status"] in ("cancelled", "stopped"):
                    self._save(job_id)
                    continue
                if code == 0 and (folder / "summary.json").is_file():
                    state["status"] = "done"
                else:
                    state.update(
                        status="failed", error=_last_line(folder / "log.txt") or f"exit status {code}"
                    )
                self._save(job_id)

    def _save(self, job_id: str) -> None:
        """The job's state into its folder (lock held), where the browser's Maps panel reads it."""
        write_state(self.directory / job_id, self._state[job_id])

    def _start(self, folder: Path) -> subprocess.Popen:
        grid = json.loads((folder / "grid.json").read_text(encoding="utf-8"))
        cmd = [*self.command, "--grid", str(folder / "grid.json"),
               "--out", str(folder / "map.zarr"), "--plot", str(folder / "plots"), "--workers",
               str(self.workers), "--json", "--summary", str(folder / "summary.json")]  # fmt: skip
        if grid.get("force"):
            cmd.append("--force")
        env = {**os.environ, "CONSOLE_EXIT_WITH_PARENT": str(os.getpid()), "CONSOLE_NICE": str(WORKER_NICE),
               "TQDM_DISABLE": "1"}  # fmt: skip
        log = open(folder / "log.txt", "ab")
        try:
            # No preexec_fn (unsafe in a threaded server): the CLI lowers its own priority (CONSOLE_NICE).
            return subprocess.Popen(
                cmd, stdout=subprocess.DEVNULL, stderr=log, env=env, start_new_session=True
            )
        finally:
            log.close()


def _end(proc: subprocess.Popen) -> None:
    """End the run's whole process group (the map and its local cluster)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        return
    try:
        proc.wait(5.0)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _last_line(path: Path) -> str | None:
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
    except OSError:
        return None
    errors = [ln for ln in lines if ln.startswith("error:")]
    return (errors or lines)[-1] if lines else None
