"""The loop client's snapshot history: read by request threads while its reader thread pushes."""

import threading

import pytest

from console.sim.snapshot_history import SnapshotHistory, seen


def test_readers_find_each_pushed_snapshot_while_one_thread_pushes():
    history = SnapshotHistory(span_s=2.0)  # nothing a lagging reader asks for is dropped meanwhile
    stop, errors = threading.Event(), []
    last = [0.0]  # the latest time pushed

    def read() -> None:
        while not stop.is_set():
            t = last[0]
            snap = history.at(t)
            if snap is None or snap["time_s"] != t:
                errors.append((t, snap))

    history.push({"time_s": 0.0})
    readers = [threading.Thread(target=read) for _ in range(3)]
    for r in readers:
        r.start()
    for i in range(1, 20_000):
        history.push({"time_s": 1e-4 * i})
        last[0] = 1e-4 * i
    stop.set()
    for r in readers:
        r.join()
    assert not errors, errors[:3]
    assert history.at(0.0)["time_s"] == pytest.approx(1e-4 * 19_999 - 2.0, abs=1e-4)  # the oldest kept
    live = {"time_s": 1.9999, "delay_ms": {"backward": 20}, "camera": {"video_latency_ms": 10}}
    assert seen(history, live)["time_s"] == pytest.approx(1.9699)
