"""Reading the loop's latest snapshot for HTTP: 503 when there is none, JSON encoded once per snapshot.

The loop publishes a new snapshot dict every 10 ms and :meth:`LoopClient.snapshot` hands out the same
object until the next one, so encoding is cached on that object's identity: under many clients polling
``GET /api/state`` each snapshot is validated and serialized once, not once per request.
"""

from __future__ import annotations

import threading

from fastapi import HTTPException, status

from console.api.schemas import StatePublic


def latest_snapshot(loop) -> dict:
    if not getattr(loop, "alive", True):
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail="the loop process has stopped")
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
        encoded = StatePublic.model_validate(snap).model_dump_json().encode()
        with self._lock:
            self._source, self._encoded = snap, encoded
        return encoded
