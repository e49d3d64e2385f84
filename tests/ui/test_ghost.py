"""The lab view's ghost: the slave where the operator's video shows it, from the operator's view's history."""

import numpy as np
import pytest
import viser.transforms as vtf

from console.sim import commands as cmd
from console.sim.world import World
from console.ui.ghost import GHOST, OperatorGhost
from console.ui.operator_view import OPERATOR_ROOT, OperatorViews, video_delay_s
from console.ui.scene import FULCRUM, SceneView, client_scene
from tests.ui.conftest import publish
from tests.ui.wsclient import RawClient


def _moving_world(backward_ms: float, latency_ms: float) -> World:
    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 50, "backward": backward_ms}}))
    w.handle(cmd.SetCamera({"video_latency_ms": latency_ms}))
    w.handle(cmd.SetMasterTarget(tuple(w.target_p + np.array([0.02, 0.01, -0.03])), (1.0, 0.0, 0.0, 0.0)))
    return w


def _pose(handle) -> np.ndarray:
    return np.concatenate([handle.wxyz, handle.position])


def test_the_ghost_stands_where_the_lab_drew_the_slave_one_video_delay_ago(server):
    w = _moving_world(100, 50)
    views = OperatorViews(server, client_scene(None, OPERATOR_ROOT))
    ghost = OperatorGhost(server, None)
    lab = SceneView(server, None, root="/check", room=False)  # the lab's drawing, to compare with
    drawn: dict[float, dict[str, np.ndarray]] = {}
    snaps: dict[float, dict] = {}
    for _ in range(40):
        for _ in range(10):
            w.step()
        live = w.snapshot()
        lab.update(live)
        drawn[live["time_s"]] = {k: _pose(h) for k, h in lab._bodies["slave"].items()}
        snaps[live["time_s"]] = live
        ghost.update(views.push(live), live)
    assert video_delay_s(live) == pytest.approx(0.15)
    assert ghost.frame.visible
    assert ghost.shown_time_s == pytest.approx(live["time_s"] - 0.15, abs=1e-9)  # a snapshot each 10 ms
    then = drawn[ghost.shown_time_s]
    for name, handle in ghost.bodies.items():
        assert np.allclose(_pose(handle), then[name], atol=1e-5), name  # the lab's slave, back then
    now = drawn[live["time_s"]]
    moved = [k for k, h in ghost.bodies.items() if not np.allclose(_pose(h), now[k], atol=1e-4)]
    assert "gripper" in moved  # the slave has moved on since
    # The tool's last body carries the delayed snapshot's tool pose: its axis through the tip, behind it.
    shown = snaps[ghost.shown_time_s]["slave"]["pose"]
    R = vtf.SO3(ghost.bodies["gripper"].wxyz).as_matrix()
    assert np.allclose(R, vtf.SO3(np.asarray(shown["wxyz"])).as_matrix(), atol=1e-5)
    along = R.T @ (np.asarray(shown["position_m"]) - ghost.bodies["gripper"].position)
    assert np.allclose(along[:2], 0.0, atol=1e-5) and 0.0 < along[2] < 0.05
    assert "base" not in ghost.bodies and {"tool_arm", "jaw_1", "platform"} <= set(ghost.bodies)


def test_without_a_video_delay_or_when_switched_off_there_is_no_ghost(server):
    w = _moving_world(0, 0)
    views = OperatorViews(server, client_scene(None, OPERATOR_ROOT))
    ghost = OperatorGhost(server, None)
    for _ in range(5):
        w.step()
        live = w.snapshot()
        ghost.update(views.push(live), live)
    assert not ghost.frame.visible  # it would sit exactly on the slave
    w.handle(cmd.PatchConfig({"delay_ms": {"backward": 30}}))
    for _ in range(50):
        w.step()
        live = w.snapshot()
        ghost.update(views.push(live), live)
    assert ghost.frame.visible
    ghost.enabled = False
    ghost.update(views.push(live), live)
    assert not ghost.frame.visible


def test_the_console_draws_the_ghost_for_the_lab_and_its_checkbox_switches_it(ui, loop):
    assert ui.ghost_box.value and ui.ghost.enabled  # on by default
    ui.ghost_box.value = False
    assert not ui.ghost.enabled
    publish(ui, loop)
    assert not ui.ghost.frame.visible
    ui.ghost_box.value = True
    assert ui.ghost.enabled


def test_the_ghost_hangs_from_the_fulcrum_that_an_operators_browser_hides(server):
    assert GHOST.startswith(f"{FULCRUM}/")
    views = OperatorViews(server, client_scene(None, OPERATOR_ROOT))
    ghost = OperatorGhost(server, None)
    w = _moving_world(100, 0)
    with RawClient(server) as a, RawClient(server) as b:
        views.choose(a.handle, True)
        for _ in range(20):
            for _ in range(10):
                w.step()
            live = w.snapshot()
            with server.atomic():
                shown = views.push(live)
                ghost.update(shown, live)
            views.draw(shown)
        assert ghost.frame.visible
        for client in (a, b):  # both get the shared ghost ...
            assert client.wait_for(lambda c: any(m.get("name") == f"{GHOST}/gripper" for m in c.messages()))

        # ... and in A alone an invisible frame of its own replaces the fulcrum the ghost hangs from.
        def hides_the_fulcrum(c: RawClient) -> bool:
            return any(
                m["type"] == "SetSceneNodeVisibilityMessage" and m["name"] == FULCRUM and not m["visible"]
                and m["owner"] == str(c.client_id) for m in c.messages()
            )  # fmt: skip

        assert a.wait_for(hides_the_fulcrum)
        assert not hides_the_fulcrum(b) and not any(m.get("owner") for m in b.messages())
