"""The book both job managers keep (experiments, reconstructions): jobs by id in submission order, the
queue of those waiting, a bound on the queue and on the finished ones kept. Thread-safe under the lock the
manager holds while it calls in (``book.lock``, re-entrant: a future already done runs its callback in
place)."""

from __future__ import annotations

import threading
import uuid
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any, Generic, Protocol, TypeVar


class QueueFull(RuntimeError):
    """More jobs waiting than the manager takes (HTTP 429)."""


class _Job(Protocol):
    id: str

    def public(self) -> dict[str, Any]: ...


J = TypeVar("J", bound=_Job)


def new_id() -> str:
    return uuid.uuid4().hex[:12]


class JobBook(Generic[J]):
    """``what`` names the jobs in messages ("experiments", "reconstructions"); ``finished(job)`` says
    which may be forgotten, oldest first, beyond ``history`` (and, with ``weight``, beyond ``max_weight``
    in total; the newest finished one is always kept)."""

    def __init__(
        self,
        what: str,
        *,
        max_pending: int,
        history: int,
        finished: Callable[[J], bool],
        weight: Callable[[J], int] | None = None,
        max_weight: int = 0,
        waiting: str = "queued",
        retry_hint: str = "",
    ):
        self.what, self.max_pending, self.history = what, max_pending, history
        self._finished, self._weight, self.max_weight = finished, weight, max_weight
        self._waiting, self._retry_hint = waiting, retry_hint
        self.lock = threading.RLock()
        self.jobs: OrderedDict[str, J] = OrderedDict()
        self.pending: deque[str] = deque()

    def add(self, job: J) -> None:
        """Queue ``job`` (lock held), or :class:`QueueFull`."""
        if len(self.pending) >= self.max_pending:
            queued = f"{len(self.pending)} {self.what} are already {self._waiting} (limit {self.max_pending})"
            raise QueueFull(queued + self._retry_hint)
        self.jobs[job.id] = job
        self.pending.append(job.id)
        self.trim()

    def next_pending(self) -> J | None:
        """The oldest waiting job, taken off the queue (lock held)."""
        return self.jobs[self.pending.popleft()] if self.pending else None

    def public(self, job_id: str) -> dict[str, Any] | None:
        with self.lock:
            job = self.jobs.get(job_id)
            return None if job is None else job.public()

    def listing(self) -> list[dict[str, Any]]:
        """Every job's public form, newest first."""
        with self.lock:
            return [job.public() for job in reversed(self.jobs.values())]

    def trim(self) -> None:
        """Forget the oldest finished jobs beyond the history (and the weight budget) (lock held)."""
        done = deque(j for j in self.jobs.values() if self._finished(j))
        weigh = self._weight
        if weigh is None:
            while len(done) > self.history:
                del self.jobs[done.popleft().id]
            return
        total = sum(weigh(j) for j in done)
        while len(done) > 1 and (len(done) > self.history or total > self.max_weight):
            job = done.popleft()
            total -= weigh(job)
            del self.jobs[job.id]


class BookedManager:
    """What a job manager reads from its :class:`JobBook` (``self._book``): the limits, one job, the list."""

    _book: JobBook

    @property
    def max_pending(self) -> int:
        return self._book.max_pending

    @property
    def history(self) -> int:
        return self._book.history

    def get(self, job_id: str) -> dict[str, Any] | None:
        return self._book.public(job_id)

    def list(self) -> list[dict[str, Any]]:
        return self._book.listing()
