"""The book both job managers keep: a bounded queue, ids in order, finished jobs forgotten oldest first."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from console.api.jobs import JobBook, QueueFull, new_id


@dataclass
class _Job:
    id: str
    done: bool = False
    size: int = 0

    def public(self) -> dict:
        return {"id": self.id, "done": self.done}


def test_a_full_queue_refuses_and_the_next_pending_is_the_oldest():
    book: JobBook[_Job] = JobBook("tries", max_pending=2, history=5, finished=lambda j: j.done,
                                  retry_hint="; retry")  # fmt: skip
    a, b = _Job(new_id()), _Job(new_id())
    with book.lock:
        book.add(a)
        book.add(b)
        with pytest.raises(QueueFull, match=r"2 tries are already queued \(limit 2\); retry"):
            book.add(_Job(new_id()))
        assert book.next_pending() is a
    assert [j["id"] for j in book.listing()] == [b.id, a.id]  # newest first
    assert book.public(a.id) == {"id": a.id, "done": False} and book.public("nope") is None


def test_finished_jobs_beyond_the_history_or_the_weight_are_forgotten_oldest_first():
    plain: JobBook[_Job] = JobBook("jobs", max_pending=10, history=2, finished=lambda j: j.done)
    weighed: JobBook[_Job] = JobBook("jobs", max_pending=10, history=5, finished=lambda j: j.done,
                                     weight=lambda j: j.size, max_weight=100)  # fmt: skip
    for book in (plain, weighed):
        with book.lock:
            for i in range(4):
                book.add(_Job(f"j{i}", done=True, size=60))
                book.pending.clear()
            book.add(_Job("running"))
    assert list(plain.jobs) == ["j2", "j3", "running"]  # the history: two finished
    assert list(weighed.jobs) == ["j3", "running"]  # 60 + 60 > 100: the newest finished stays alone
