"""The Supervisory tab: picked points become a plan on Run, Abort aborts it, progress follows the plan."""

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.world import World
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI, layout
from console.ui.scene import FULCRUM, WAYPOINTS
from console.ui.supervisory_panel import MARKER_COLORS, assist_text, plan_text
from tests.ui.conftest import publish
from tests.ui.fakes import InlineLoop
from tests.ui.wsclient import RawClient

#: Three points just above the World's default tissue (a bump whose top is 112 mm below the fulcrum).
POINTS = ([0.0, 0.0, 0.105], [0.005, 0.0, 0.105], [0.005, 0.005, 0.105])


@pytest.fixture
def world_ui(server):
    loop = InlineLoop(World())
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    ui.supervisory.mode.value = "supervisory"  # the dropdown, as a browser sets it
    yield ui, loop
    ui.stop()


def _submitted(loop) -> list:
    return [c for c in loop.sent if isinstance(c, cmd.SubmitPlan)]


def _ray_onto(point_fulcrum) -> tuple[np.ndarray, np.ndarray]:
    """A click's ray (world frame) from the fulcrum through ``point_fulcrum``."""
    T = layout.T_WORLD_FULCRUM
    return T[:3, 3].copy(), T[:3, :3] @ np.asarray(point_fulcrum, dtype=float)


def test_the_mode_dropdown_patches_the_live_config(world_ui):
    _ui, loop = world_ui
    assert loop.world.config.mode == "supervisory"
    assert any(isinstance(c, cmd.PatchConfig) and c.patch == {"mode": "supervisory"} for c in loop.sent)


def test_a_click_on_the_tissue_picks_a_point_on_it_and_run_sends_the_picked_points(world_ui):
    ui, loop = world_ui
    sup = ui.supervisory
    sup.pick.value = True  # "Pick waypoints": plain clicks now pick
    assert sup._click is not None
    picked = [sup.pick_ray(*_ray_onto([dx, 0.0, 0.1])) for dx in (-0.004, 0.0, 0.004)]
    assert all(p is not None for p in picked)
    for p in picked:  # on the drawn bump, lifted 1 mm along its normal: 111 mm deep near its top
        assert 0.109 < p[2] < 0.112
    sup.settings["speed_m_s"].value = 20.0
    sup.settings["press_n"].value = 0.0
    assert sup.run()
    (sent,) = _submitted(loop)
    assert [w["position_m"] for w in sent.waypoints] == [[float(x) for x in p] for p in picked]
    assert all(w["speed_m_s"] == pytest.approx(0.02) and "press_n" not in w for w in sent.waypoints)
    assert loop.world.supervisory.plan_json()["state"] == "queued"
    sup.pick.value = False
    assert sup._click is None


def test_a_click_on_a_mesh_tissue_picks_on_the_loops_own_surface(world_ui):
    """A reconstructed mesh used as tissue has no patch in the scene: the pick asks the loop (TissueHit)."""
    ui, loop = world_ui
    xs = np.linspace(-0.03, 0.03, 13)
    gx, gy = np.meshgrid(xs, xs)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.1)])  # a flat sheet 100 mm down
    # Wound so that the normals face the fulcrum (-z), the free side.
    faces = [(i * 13 + j, (i + 1) * 13 + j, i * 13 + j + 1) for i in range(12) for j in range(12)]
    faces += [(i * 13 + j + 1, (i + 1) * 13 + j, (i + 1) * 13 + j + 1) for i in range(12) for j in range(12)]
    loop.world.handle(cmd.SetTissueMesh(vertices, np.array(faces), "reconstruction 1"))
    publish(ui, loop)
    assert ui.scene.tissue_patch is None  # drawn by the reconstruction layer, not as a patch
    sup = ui.supervisory
    p = sup.pick_ray(*_ray_onto([0.004, -0.002, 0.1]))
    assert p is not None
    np.testing.assert_allclose(p, [0.004, -0.002, 0.099], atol=2e-5)  # on the sheet, lifted 1 mm to the tool
    assert sup.pick_ray(*_ray_onto([0.0, 0.0, -0.1])) is None  # pointing away: a miss, no waypoint
    assert len(sup.points) == 1


def test_abort_sends_abort_plan_for_the_submitted_plan(world_ui):
    ui, loop = world_ui
    sup = ui.supervisory
    for p in POINTS:
        sup.add_point(p)
    assert sup.run()
    publish(ui, loop, 100)
    assert sup.abort()
    aborts = [c for c in loop.sent if isinstance(c, cmd.AbortPlan)]
    assert aborts and aborts[-1].plan_id == sup.submitted_id
    snap = publish(ui, loop, 600)
    assert snap["plan"]["state"] == "aborted"
    assert "**aborted**" in sup.progress.content


def test_the_progress_text_and_markers_follow_the_plan(world_ui):
    ui, loop = world_ui
    sup = ui.supervisory
    for p in POINTS:
        sup.add_point(p)
    assert [tuple(m.color) for m in sup._markers] == [MARKER_COLORS["draft"]] * 3
    assert all(m.name.startswith(WAYPOINTS) for m in sup._markers) and not WAYPOINTS.startswith(FULCRUM)
    sup.settings["speed_m_s"].value = 20.0
    sup.settings["hold_s"].value = 0.0
    assert sup.run()
    seen = set()
    for _ in range(20):
        snap = publish(ui, loop, 100)
        seen.add((snap["plan"]["state"], snap["plan"]["current_waypoint"]))
        assert plan_text(snap["plan"]) in sup.progress.content
        states = [w["state"] for w in snap["plan"]["waypoints"]]
        assert [tuple(m.color) for m in sup._markers] == [MARKER_COLORS[s] for s in states]
        if snap["plan"]["state"] == "done":
            break
    assert ("running", 0) in seen and ("running", 2) in seen
    assert "**done**" in sup.progress.content and "2 reached" in sup.progress.content
    assert [tuple(m.color) for m in sup._markers] == [MARKER_COLORS["reached"]] * 3


def test_a_refused_plan_says_why_with_the_waypoint_and_reddens_its_marker(world_ui):
    ui, _loop = world_ui
    sup = ui.supervisory
    sup.add_point(POINTS[0])
    sup.add_point([0.0, 0.0, 0.2])  # deep inside the tissue
    assert not sup.run()
    assert sup.refusal is not None and sup.refusal[0] == 1
    assert "Plan refused" in sup.progress.content and "waypoint 1" in sup.progress.content
    assert tuple(sup._markers[1].color) == MARKER_COLORS["refused"]
    assert tuple(sup._markers[0].color) == MARKER_COLORS["draft"]
    sup.clear()
    assert not sup.points and not sup._markers and sup.refusal is None


def test_the_markers_reach_the_browser(server, world_ui):
    ui, _loop = world_ui
    with RawClient(server) as c:
        ui.supervisory.add_point(POINTS[0])
        name = f"{WAYPOINTS}/waypoint_0"
        assert c.wait_for(lambda c: name in {m.get("name") for m in c.messages()})


def test_the_shared_mode_line_says_whether_the_slave_confirmed_the_last_command(world_ui):
    ui, loop = world_ui
    ui.supervisory.mode.value = "shared"
    snap = publish(ui, loop, 50)
    assert ui.supervisory.assist.visible and not ui.supervisory.plan_folder.visible
    assert ui.supervisory.assist.content == assist_text(snap["assist"])
    assert "not yet confirmed" in assist_text({"confirmed": False})
    text = assist_text({"confirmed": True, "confirmation_age_s": 1.25, "round_trip_s": 0.4})
    assert "confirmed" in text and "1.2 s ago" in text and "400 ms" in text


def test_a_ray_picks_the_nearest_crossing_of_the_patch_lifted_along_its_outward_normal():
    from console.ui import picking
    from console.ui.tissue import plane_patch

    patch = plane_patch((0.0, 0.0, 0.1), (0.0, 0.0, -1.0), 0.1, 5)  # the plane z = 0.1, facing the fulcrum
    point = picking.pick(patch, (0.0, 0.0, 0.0), (0.01, 0.02, 1.0), lift_m=0.002)
    assert point is not None and np.allclose(point, [0.001, 0.002, 0.098])
    assert picking.pick(patch, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)) is None  # away from it
    assert picking.pick(patch, (0.0, 0.0, 0.0), (1.0, 0.0, 0.5)) is None  # past its edge
    assert picking.pick(None, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)) is None  # no patch drawn


def test_the_tab_says_when_a_holding_robot_would_stop_a_plan_at_once(world_ui):
    ui, loop = world_ui
    sup = ui.supervisory
    snap = loop.snapshot()
    sup.sync({**snap, "mode": "holding"})
    assert "**holding**" in sup.progress.content and "Enable first" in sup.progress.content
    sup.sync(snap)
    assert "Enable first" not in sup.progress.content


def test_an_observers_click_picks_nothing(world_ui):
    from console.auth.roles import Actor
    from console.ui.control_lease import Signer

    ui, _loop = world_ui
    sup = ui.supervisory
    signer = Signer(server=None, enabled=False)  # type: ignore[arg-type]
    signer.enabled = True
    signer.actors[3] = Actor("olga", "observer", "browser #3", 3)
    signer.actors[4] = Actor("otto", "operator", "browser #4", 4)
    sup.signer = signer
    assert sup.pick_ray(*_ray_onto([0.0, 0.0, 0.1]), 3) is None and sup.points == []
    assert sup.pick_ray(*_ray_onto([0.0, 0.0, 0.1]), 4) is not None and len(sup.points) == 1
