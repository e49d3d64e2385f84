"""Headless experiment jobs for the REST API: a bounded queue, bounded concurrency, progress, bounded history.

Jobs run in worker processes (spawned, niced) so a numpy-heavy run neither holds the API's GIL nor steals
the real-time loop's core; they never touch the live loop. A worker reports progress through a queue that
one reader thread folds into the job table. The runner is named by a path (``"module:function"``) so the
worker can import it; it has the signature of :func:`console.sim.experiment.run_experiment`.
"""

from __future__ import annotations

import functools
import importlib
import multiprocessing as mp
import os
import queue
import threading
import time
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from console.api.jobs import BookedManager, JobBook, new_id
from console.lifetime import exit_with_parent

DEFAULT_RUNNER = "console.sim.experiment:run_experiment"
#: Runs at once: one leaves the second core of a two-core machine to the loop and the servers.
MAX_WORKERS = 1
#: Jobs waiting beyond this are refused (HTTP 429) instead of piling up without bound.
MAX_PENDING = 32
#: Finished jobs kept for GET; older ones are forgotten first.
HISTORY = 200
#: Workers run at this niceness so the loop process keeps its rate.
WORKER_NICE = 10
#: A worker reports progress at most this often (s), however often the runner calls back.
PROGRESS_EVERY_S = 0.1


class NotCancellable(RuntimeError):
    pass


def load(path: str) -> Any:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass
class Job:
    id: str
    params: dict[str, Any]
    created_s: float
    status: str = "queued"
    progress: float = 0.0
    started_s: float | None = None
    finished_s: float | None = None
    metrics: dict[str, Any] | None = None
    error: str | None = None
    future: Future | None = field(default=None, repr=False)

    def public(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "status": self.status,
            "progress": self.progress,
            "params": dict(self.params),
            "created_s": self.created_s,
            "started_s": self.started_s,
            "finished_s": self.finished_s,
            "metrics": self.metrics,
            "error": self.error,
        }


class ExperimentManager(BookedManager):
    """Submit, watch and cancel headless experiments. Thread-safe; the pool starts on first submit."""

    def __init__(
        self,
        runner: str = DEFAULT_RUNNER,
        *,
        tasks: tuple[str, ...] | None = None,
        max_workers: int = MAX_WORKERS,
        max_pending: int = MAX_PENDING,
        history: int = HISTORY,
    ):
        self.runner = runner
        self._tasks = tasks
        self.max_workers = max_workers
        self._book: JobBook[Job] = JobBook(
            "experiments", max_pending=max_pending, history=history,
            finished=lambda j: j.status in ("done", "failed", "cancelled"),
        )  # fmt: skip
        self._lock = self._book.lock
        self._running = 0
        self._pool: ProcessPoolExecutor | None = None
        self._progress_q: Any = None
        self._reader: threading.Thread | None = None
        self._closed = threading.Event()

    # catalogue -------------------------------------------------------------------------------------
    def tasks(self) -> tuple[str, ...]:
        """Task names the runner knows (its module's ``TASKS``), loaded on first use."""
        if self._tasks is None:
            module = self.runner.partition(":")[0]
            self._tasks = tuple(importlib.import_module(module).TASKS)
        return self._tasks

    # jobs ------------------------------------------------------------------------------------------
    def submit(self, params: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            if self._closed.is_set():
                raise RuntimeError("the experiment manager is closed")
            job = Job(id=new_id(), params=dict(params), created_s=time.time())
            self._book.add(job)
            self._dispatch()
            return job.public()

    def cancel(self, job_id: str) -> dict[str, Any] | None:
        """Cancel a queued job; a running or finished one raises :class:`NotCancellable`."""
        with self._lock:
            job = self._book.jobs.get(job_id)
            if job is None:
                return None
            if job.status != "queued":
                raise NotCancellable(
                    f"experiment {job_id} is {job.status}; only a queued one can be cancelled"
                )
            self._book.pending.remove(job_id)
            job.status = "cancelled"
            job.finished_s = time.time()
            return job.public()

    def close(self, timeout_s: float = 5.0) -> None:
        self._closed.set()
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            # A running job is abandoned: its worker is ended so the process exits promptly (the pool
            # has no public way to end a busy worker before Python 3.14).
            workers = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers:
                proc.terminate()
            for proc in workers:
                proc.join(timeout_s)
        if self._reader is not None:
            self._reader.join(1.0)

    # internals -------------------------------------------------------------------------------------
    def _dispatch(self) -> None:
        """Hand queued jobs to the pool while a worker is free (lock held).

        The pool would pre-load its call queue and so make waiting jobs uncancellable; holding them here
        keeps them cancellable until a worker actually takes them.
        """
        while self._book.pending and self._running < self.max_workers:
            job = self._book.next_pending()
            assert job is not None
            job.future = self._ensure_pool().submit(_run_job, self.runner, job.id, job.params)
            self._running += 1
            job.future.add_done_callback(functools.partial(self._finish, job.id))

    def _ensure_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            ctx = mp.get_context("spawn")
            if self._progress_q is None:
                self._progress_q = ctx.Queue()
                self._reader = threading.Thread(target=self._read_progress, daemon=True, name="exp-progress")
                self._reader.start()
            self._pool = ProcessPoolExecutor(
                self.max_workers,
                mp_context=ctx,
                initializer=_init_worker,
                initargs=(self._progress_q, os.getpid()),
            )
        return self._pool

    def _read_progress(self) -> None:
        while not self._closed.is_set():
            try:
                job_id, kind, value = self._progress_q.get(timeout=0.1)
            except (queue.Empty, EOFError, OSError, ValueError):
                continue
            with self._lock:
                job = self._book.jobs.get(job_id)
                if job is None or job.status not in ("queued", "running"):
                    continue
                if kind == "started":
                    job.status = "running"
                    job.started_s = value
                elif kind == "progress":
                    job.status = "running"
                    job.progress = max(job.progress, min(1.0, max(0.0, float(value))))

    def _finish(self, job_id: str, fut: Future) -> None:
        with self._lock:
            self._running -= 1
            job = self._book.jobs.get(job_id)
            if job is not None:
                job.finished_s = time.time()
                try:
                    metrics = fut.result()
                except CancelledError:
                    job.status = "cancelled"
                except BrokenProcessPool:
                    job.status, job.error = "failed", "the experiment worker died"
                    self._pool = None  # the next job starts a fresh pool
                except Exception as exc:
                    job.status, job.error = "failed", f"{type(exc).__name__}: {exc}"
                else:
                    job.status, job.progress, job.metrics = "done", 1.0, metrics
                    job.started_s = job.started_s or job.finished_s
                self._book.trim()
            if not self._closed.is_set():
                self._dispatch()


# worker side -----------------------------------------------------------------------------------------
_progress_q: Any = None


def _init_worker(progress_q, parent_pid: int) -> None:
    global _progress_q
    _progress_q = progress_q
    exit_with_parent(parent_pid)  # a console killed outright leaves no worker behind
    try:
        os.nice(WORKER_NICE)
    except OSError:
        pass


def _run_job(runner: str, job_id: str, params: dict[str, Any]) -> dict[str, Any]:
    q = _progress_q
    q.put((job_id, "started", time.time()))
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_EVERY_S:
            last[0] = now
            q.put((job_id, "progress", float(fraction)))

    return load(runner)(**params, progress=progress)
