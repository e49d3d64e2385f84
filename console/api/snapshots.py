"""Reaching the loop from a handler: its latest snapshot (JSON encoded once per snapshot) and its answers.

A loop process that has stopped is a 503 at once, not after a call's timeout. Handlers ask through
:func:`ask_async`: under many clients every hop to a worker thread and back costs the request a full turn
of the busy event loop, so a handler that waits in a worker thread is several times slower than one that
awaits the answer.

The loop publishes a new snapshot dict every 10 ms and :meth:`LoopClient.snapshot` hands out the same
object until the next one, so encoding is cached on that object's identity: under many clients polling
``GET /api/state`` each snapshot is validated and serialized once, not once per request.
"""

from __future__ import annotations

import json
import threading

from fastapi import HTTPException, status
from fastapi.concurrency import run_in_threadpool

from console.api.schemas import StatePublic

#: How long a handler waits for the loop to answer a command: it answers within a tick (1 ms) when
#: healthy, so a wait this long means it is stuck.
CALL_TIMEOUT_S = 1.0


def _require_alive(loop) -> None:
    if not getattr(loop, "alive", True):
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail="the loop process has stopped")


async def ask_async(loop, command):
    """Send ``command`` and wait for the loop's answer on the event loop, in no worker thread (a refusal
    raises LoopError, mapped by errors.py). A loop without ``call_async`` (a stand-in in tests) is asked
    from a worker thread instead."""
    _require_alive(loop)
    call_async = getattr(loop, "call_async", None)
    if call_async is None:
        return await run_in_threadpool(loop.call, command, timeout_s=CALL_TIMEOUT_S)
    return await call_async(command, timeout_s=CALL_TIMEOUT_S)


#: Snapshots older than this mean a stalled loop: health fails (the loop publishes every 10 ms).
STALE_AFTER_S = 0.5


def snapshot_age_s(loop) -> float | None:
    """Age of the loop's latest snapshot (None: unknown, as for a stand-in loop without the clock)."""
    age = getattr(loop, "snapshot_age_s", None)
    return None if age is None else age()


def with_age(body: bytes, loop, recorder=None, registrations=None) -> bytes:
    """The encoded snapshot ``body`` with its age in ms added (per request: the bytes are cached), the
    recorder's backlog when one records, and the registrations' active overlay (``null`` when none): the
    overlay is the API's and the 3D scene's, never the loop's (the slave does not touch it), so it joins
    the snapshot here rather than travelling to the loop and back."""
    age = snapshot_age_s(loop)
    extra = b',"age_ms":null' if age is None else b',"age_ms":%.1f' % (1e3 * age)
    if recorder is not None:
        backlog, dropped = recorder.backlog_s, recorder.dropped_rows
        extra += b',"recorder":{"backlog_s":%.3f,"dropped_rows":%d,"error":%s}' % (
            backlog,
            dropped,
            b"true" if recorder.error else b"false",
        )
    if registrations is not None:
        extra += b',"overlay":' + json.dumps(registrations.overlay()).encode()
    return body[:-1] + extra + b"}"


def latest_snapshot(loop) -> dict:
    _require_alive(loop)
    try:
        return loop.snapshot()
    except RuntimeError as exc:  # no snapshot published yet (loop still starting)
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=str(exc)) from exc


class SnapshotEncoder:
    """JSON bytes of the latest snapshot, validated against :class:`StatePublic`."""

    def __init__(self):
        self._lock = threading.Lock()
        self._source: dict | None = None
        self._encoded = b""

    def encode(self, snap: dict) -> bytes:
        with self._lock:
            if snap is self._source:
                return self._encoded
        encoded = StatePublic.model_validate(snap).model_dump_json(exclude={"age_ms", "recorder"}).encode()
        with self._lock:
            self._source, self._encoded = snap, encoded
        return encoded
