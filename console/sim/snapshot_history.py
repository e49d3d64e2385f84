"""How late the operator's video is, and the loop's recent snapshots to look that far back in.

A surgeon at a console sees the site through the scope, and under delay that picture is late: by the
backward channel's delay plus the video's own latency (``camera.video_latency_ms``). :class:`SnapshotHistory`
keeps the recent snapshots by loop time (the loop's own states, no second simulation), :func:`video_delay_s`
says how late the video is, and :func:`seen` picks the snapshot it shows now. The browser's operator's view
(``console.ui.operator_view``) and the REST API's scope image (``GET /api/camera/frame.png``) both use them,
so both show the same moment.
"""

from __future__ import annotations

import bisect
import collections
import threading

#: Loop time the history spans (s): the longest backward delay plus the largest video latency, and margin.
HISTORY_S = 3.0
#: Loop times are multiples of the sample time: a time this close to a snapshot's is that snapshot's.
_TIME_TOL_S = 1e-9


class SnapshotHistory:
    """The recent snapshots by loop time (``time_s``), oldest first, ``span_s`` of them; cleared when the
    loop's time goes back (a reset). Thread-safe: one thread may push while others read."""

    def __init__(self, span_s: float = HISTORY_S):
        self.span_s = float(span_s)
        self._lock = threading.Lock()
        self._times: collections.deque[float] = collections.deque()
        self._snaps: collections.deque[dict] = collections.deque()

    def push(self, snap: dict) -> None:
        t = float(snap["time_s"])
        with self._lock:
            if self._times and t < self._times[-1]:
                self._times.clear()
                self._snaps.clear()
            if self._times and t == self._times[-1]:
                self._snaps[-1] = snap
                return
            self._times.append(t)
            self._snaps.append(snap)
            while self._times[0] < t - self.span_s - _TIME_TOL_S:
                self._times.popleft()
                self._snaps.popleft()

    def at(self, t_s: float) -> dict | None:
        """The latest snapshot taken at or before loop time ``t_s`` (the oldest kept if ``t_s`` is older; None
        when empty)."""
        with self._lock:
            if not self._times:
                return None
            i = bisect.bisect_right(self._times, float(t_s) + _TIME_TOL_S) - 1
            return self._snaps[max(i, 0)]

    def __len__(self) -> int:
        return len(self._times)


def video_delay_s(snap: dict) -> float:
    """How late the operator's video is: the backward channel's delay plus the video's latency (s)."""
    camera = snap.get("camera") or {}
    return 1e-3 * (float(snap["delay_ms"]["backward"]) + float(camera.get("video_latency_ms", 0.0)))


def seen(history: SnapshotHistory, live: dict, lag_s: float = 0.0) -> dict | None:
    """The snapshot the operator's video shows while the loop is at ``live`` (``lag_s`` later, when the
    loop took ``live`` that long ago and its clock ran on meanwhile)."""
    return history.at(float(live["time_s"]) + lag_s - video_delay_s(live))
