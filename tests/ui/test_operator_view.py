"""The operator's view: the site as late as its video, from the loop's own snapshots, in one browser only."""

import math
import time

import numpy as np
import pytest
import viser.transforms as vtf

from console.sim import commands as cmd
from console.sim.world import World
from console.ui.operator_view import (
    CIRCLE_MARGIN,
    MASK,
    MASK_DISTANCE_M,
    OPERATOR_NEAR_M,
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


def test_the_camera_follows_the_scope_and_shows_its_whole_circular_field():
    w = World()
    w.step()
    snap = w.snapshot()
    position, look_at, up, fov = scope_camera(snap)
    axis = (look_at - position) / np.linalg.norm(look_at - position)
    assert abs(axis @ up) < 1e-9
    half = math.radians(snap["camera"]["fov_deg"]) / 2
    assert math.tan(fov / 2) == pytest.approx(CIRCLE_MARGIN * math.tan(half))  # the circle fits the height
    *_, narrow = scope_camera(snap, aspect=0.5)  # a page twice as tall as wide: the circle fits its width
    assert math.tan(narrow / 2) == pytest.approx(2 * CIRCLE_MARGIN * math.tan(half))
    assert scope_camera({"time_s": 0.0}) is None  # a loop without a camera arm


def _mask_half_angle(mask) -> float:
    """The half-angle of the mask's hole seen from the camera (its unit ring scaled to the field's edge)."""
    sx, sy, sz = (float(v) for v in np.broadcast_to(mask.scale, (3,)))
    assert sx == pytest.approx(sy)
    return math.atan2(sx, sz)


@pytest.mark.parametrize("fov_deg", [68.0, 90.0])
def test_the_mask_is_the_scopes_circular_field_and_the_camera_stays_on_the_scope(server, fov_deg):
    views = OperatorViews(server, client_scene(None, OPERATOR_ROOT))
    w = World()
    w.handle(cmd.SetCamera({"fov_deg": fov_deg}))
    with RawClient(server) as a, RawClient(server) as b:
        views.choose(a.handle, True)
        w.step()
        views.step(w.snapshot())
        view = views.views[a.handle.client_id]
        mask = view.mask
        assert mask.visible and _mask_half_angle(mask) == pytest.approx(math.radians(fov_deg) / 2)
        # On the camera, just beyond its near plane: the ring's hole is the field's edge in the picture.
        position, look_at, up, fov = scope_camera(w.snapshot(), 800 / 600)
        assert np.allclose(mask.position, position)
        R = vtf.SO3(mask.wxyz).as_matrix()
        assert np.allclose(R[:, 2], (look_at - position) / np.linalg.norm(look_at - position))
        assert np.allclose(-R[:, 1], up)
        assert a.handle.camera.fov == pytest.approx(fov) and OPERATOR_NEAR_M < MASK_DISTANCE_M
        assert MASK_DISTANCE_M == pytest.approx(float(np.broadcast_to(mask.scale, (3,))[2]))
        # The arm moves: mask and camera go with it; the fov changes: the hole with it.
        w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.1}, "fov_deg": 76.0}))
        for _ in range(300):
            w.step()
        views.step(w.snapshot())
        moved, *_ = scope_camera(w.snapshot())
        assert np.linalg.norm(moved - position) > 1e-3 and np.allclose(mask.position, moved)
        assert _mask_half_angle(mask) == pytest.approx(math.radians(76.0) / 2)
        # The browser drags its camera away: it is put back on the scope, the mask in front of it.
        a.report_camera((0.0, 1.0, 0.0, 0.0), (0.1, 0.2, 1.3))
        deadline = time.monotonic() + 5
        while not np.allclose(a.handle.camera.position, moved, atol=1e-6):
            assert time.monotonic() < deadline, "the browser's camera was not put back on the scope"
            time.sleep(0.02)
        put_back = lambda c: any(  # noqa: E731
            m["type"] == "SetCameraPositionMessage" and np.allclose(m["position"], moved)
            for m in c.messages()
        )
        assert a.wait_for(put_back)
        assert np.allclose(mask.position, moved)
        # Where it was put (the browser's own report of it, to the frame): the mask goes with it.
        wxyz = tuple(float(x) for x in mask.wxyz)
        a.report_camera(wxyz, tuple(float(x) + 5e-5 for x in moved))
        deadline = time.monotonic() + 5
        while not np.allclose(mask.position, moved + 5e-5):
            assert time.monotonic() < deadline, "the mask did not follow the browser's report"
            time.sleep(0.02)
        # Only A has it; back in the lab view it is gone and the near plane is the lab's again.
        assert not any(m.get("name") == MASK for m in b.messages())
        views.choose(a.handle, False)
        assert a.wait_for(lambda c: any(m["type"] == "RemoveSceneNodeMessage" and m["name"] == MASK
                                        for m in c.messages()))  # fmt: skip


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
