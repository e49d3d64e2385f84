"""Discrete messages through a delayed link: what does not fit the channel's fixed-length samples (a plan,
its abort) arrives whole, in order, ``delay`` samples after it was sent.

The delay is the one in force when a message is read (as for :mod:`console.teleop.channel`), so a delay
change applies to messages in flight; order is kept (a message never overtakes an earlier one).
"""

from __future__ import annotations

from collections import deque
from typing import Any


class Courier:
    """Messages stamped with the sample they were sent at; :meth:`deliver` gives those that have arrived."""

    def __init__(self) -> None:
        self._queue: deque[tuple[int, Any]] = deque()

    def __len__(self) -> int:
        return len(self._queue)

    def send(self, k: int, message: Any) -> None:
        self._queue.append((k, message))

    def deliver(self, k: int, delay_samples: int) -> list[Any]:
        """Messages sent at ``s`` with ``s + delay_samples <= k``, oldest first (removed from the queue)."""
        out = []
        q = self._queue
        while q and q[0][0] + delay_samples <= k:
            out.append(q.popleft()[1])
        return out

    def clear(self) -> None:
        self._queue.clear()
