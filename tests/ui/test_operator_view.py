"""The operator's view: the site as late as its video, from the loop's own snapshots, in one browser only."""

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.world import World
from console.ui.operator_view import (
    OPERATOR_ROOT,
    OperatorViews,
    SnapshotHistory,
    scope_camera,
    seen,
    video_delay_s,
)
from console.ui.scene import FULCRUM, client_scene
from tests.ui.wsclient import RawClient


def _run(w: World, seconds: float, every: int, history: SnapshotHistory) -> dict:
    snap = w.snapshot()
    for i in range(round(seconds / w.params.dt_s)):
        w.step()
        if i % every == 0:
            snap = w.snapshot()
            history.push(snap)
    return snap


@pytest.mark.parametrize(("backward_ms", "latency_ms"), [(0, 0), (200, 0), (150, 100)])
def test_the_view_at_t_is_the_snapshot_of_t_less_the_backward_delay_and_the_video_latency(
    backward_ms, latency_ms
):
    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 50, "backward": backward_ms}}))
    w.handle(cmd.SetCamera({"video_latency_ms": latency_ms}))
    history = SnapshotHistory()
    w.handle(cmd.SetMasterTarget(tuple(w.target_p + np.array([0.0, 0.0, 0.02])), (1.0, 0.0, 0.0, 0.0)))
    live = _run(w, 1.0, 1, history)  # a snapshot every tick: the view is exactly one video delay old
    delay = video_delay_s(live)
    assert delay == pytest.approx(1e-3 * (backward_ms + latency_ms))
    shown = seen(history, live)
    assert shown["time_s"] == pytest.approx(live["time_s"] - delay, abs=1e-9)
    if delay > 0:  # the slave moved meanwhile: the operator sees where it was
        assert shown["slave"]["pose"]["position_m"] != live["slave"]["pose"]["position_m"]
    # At the publisher's rate (a snapshot every 20 ms): the last one taken by then, at most a frame older.
    sparse = SnapshotHistory()
    live = _run(w, 1.0, 20, sparse)
    age = live["time_s"] - seen(sparse, live)["time_s"]
    assert delay - 1e-9 <= age < delay + 0.020


def test_the_history_keeps_its_span_and_starts_over_on_a_reset():
    history = SnapshotHistory(span_s=1.0)
    for i in range(300):
        history.push({"time_s": 0.01 * i})
    assert len(history) == 101 and history.at(0.0)["time_s"] == pytest.approx(1.99)  # the oldest kept
    assert history.at(3.5)["time_s"] == pytest.approx(2.99)  # the newest
    assert history.at(2.345)["time_s"] == pytest.approx(2.34)
    history.push({"time_s": 0.0})
    assert len(history) == 1


def test_the_camera_follows_the_scope():
    w = World()
    w.step()
    position, look_at, up, fov = scope_camera(w.snapshot())
    axis = (look_at - position) / np.linalg.norm(look_at - position)
    assert abs(axis @ up) < 1e-9 and 0.5 < fov < np.radians(68.0)
    assert scope_camera({"time_s": 0.0}) is None  # a loop without a camera arm


def test_only_the_browser_that_chose_it_sees_the_delayed_site(server):
    views = OperatorViews(server, client_scene(None, OPERATOR_ROOT))
    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"backward": 100}}))
    with RawClient(server) as a, RawClient(server) as b:
        views.choose(a.handle, True)
        for _ in range(40):
            for _ in range(20):
                w.step()
            views.step(w.snapshot())
        live = w.snapshot()
        view = views.views[a.handle.client_id]
        assert view.shown_time_s == pytest.approx(live["time_s"] - 0.1, abs=0.021)
        assert a.wait_for(
            lambda c: any(str(m.get("name", "")).startswith(f"{OPERATOR_ROOT}/") for m in c.messages())
        )
        hidden = [m for m in a.messages() if m.get("name") == FULCRUM and m["type"] == "FrameMessage"]
        assert hidden  # the live site shadowed in A only
        assert not any(str(m.get("name", "")).startswith(f"{OPERATOR_ROOT}/") for m in b.messages())
        views.choose(a.handle, False)
        assert a.handle.client_id not in views.views
