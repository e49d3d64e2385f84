"""Rows of a recording: decoded from ``/loop/samples`` messages, held in memory or in a bounded cache.

:func:`decode_rows` is the one decoder of the recorded rows: every read (a whole file, one chunk of it, a
few messages for an overview) stacks its messages into rows of the current layout with it. A
:class:`RowSource` is what a :class:`~console.record.reader.Recording` reads its rows from:
:class:`ArrayRows` holds them all in memory, :class:`~console.record.chunks.ChunkRows` decodes a file's
chunks on demand and keeps the latest in a :class:`RowCache` bounded in bytes.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from itertools import chain
from typing import Any, Protocol, runtime_checkable

import numpy as np

from console.record import channels as ch
from console.sim.samples import GROUPS, WIDTH, offset


class RecordingError(ValueError):
    """The file is not a readable console recording; the message says why."""


def loads(data: bytes | memoryview, topic: str, name: str) -> Any:
    """One message's JSON; a message that is not JSON is a :class:`RecordingError` naming its topic."""
    try:
        return json.loads(data.tobytes() if isinstance(data, memoryview) else data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{name}: a {topic} message is not valid JSON ({exc})") from None


def missing_groups(groups: tuple[tuple[str, int], ...]) -> tuple[str, ...]:
    """Column groups of the current layout that a file laid out as ``groups`` does not have (read as NaN)."""
    file_width = dict(groups)
    return tuple(group for group, width in GROUPS if file_width.get(group) != width)


def row_count(message: Any, k: int, name: str) -> int:
    """Rows in ``/loop/samples`` message number ``k`` (its ``n``); a message without one is refused."""
    n = message.get("n") if isinstance(message, dict) else None
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise RecordingError(f"{name}: {ch.SAMPLES} message {k} has no row count")
    return n


def decode_rows(
    messages: Sequence[Any], groups: tuple[tuple[str, int], ...], name: str, first: int = 0
) -> np.ndarray:
    """Stack decoded ``/loop/samples`` messages (numbers ``first``, ``first + 1``, ... of the file) into
    rows ``(n, WIDTH)`` of the current layout: a group the file lays out differently is NaN."""
    counts = [row_count(m, first + k, name) for k, m in enumerate(messages)]
    total = sum(counts)
    rows = np.full((total, WIDTH), np.nan)
    missing = missing_groups(groups)
    for group, width in GROUPS:
        if group in missing:
            continue
        try:
            parts = [m[group] for m in messages]
            if any(len(p) != n for p, n in zip(parts, counts, strict=True)):
                raise ValueError("row counts differ")
            block = np.array(list(chain.from_iterable(parts)), dtype=float)  # null -> NaN
            rows[:, offset(group)] = block.reshape(total, width)
        except (KeyError, TypeError, ValueError) as exc:
            where = (
                f"message {first}" if len(messages) == 1 else f"messages {first}-{first + len(messages) - 1}"
            )
            raise RecordingError(f"{name}: column group {group!r} is malformed in {where} ({exc})") from None
    return rows


@runtime_checkable
class RowSource(Protocol):
    """Where a recording's rows come from. Every method returns a new array the caller may keep."""

    @property
    def n(self) -> int: ...

    def window(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start:stop`` (clamped to the recording), ``(stop - start, WIDTH)``."""
        ...

    def take(self, indices: np.ndarray) -> np.ndarray:
        """The rows at ``indices`` (each in ``[0, n)``), in their order."""
        ...

    def array(self) -> np.ndarray:
        """All rows, ``(n, WIDTH)`` (the same array on every call: do not write to it)."""
        ...


class ArrayRows:
    """Rows held in memory."""

    def __init__(self, rows: np.ndarray):
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2:
            raise ValueError(f"rows: shape should be (n, width), got {rows.shape}")
        self._rows = rows

    @property
    def n(self) -> int:
        return len(self._rows)

    def window(self, start: int, stop: int) -> np.ndarray:
        return self._rows[max(start, 0) : max(stop, 0)].copy()

    def take(self, indices: np.ndarray) -> np.ndarray:
        return self._rows[np.asarray(indices, dtype=int)]

    def array(self) -> np.ndarray:
        return self._rows


class RowCache:
    """Decoded chunks by key, least recently used first out, never more than ``max_bytes`` of rows.

    A chunk larger than the whole bound is handed back but not kept. Thread-safe.
    """

    def __init__(self, max_bytes: int):
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self._items: OrderedDict[Hashable, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable) -> np.ndarray | None:
        with self._lock:
            rows = self._items.get(key)
            if rows is not None:
                self._items.move_to_end(key)
            return rows

    def put(self, key: Hashable, rows: np.ndarray) -> None:
        if rows.nbytes > self.max_bytes:
            return
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self.nbytes -= old.nbytes
            while self._items and self.nbytes + rows.nbytes > self.max_bytes:
                _, dropped = self._items.popitem(last=False)
                self.nbytes -= dropped.nbytes
            self._items[key] = rows
            self.nbytes += rows.nbytes

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self.nbytes = 0
