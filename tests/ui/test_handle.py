"""The handle gizmo: dragging it moves the operator's target; otherwise it follows the loop's target."""

import numpy as np

from console.sim.commands import Reset, SetMasterTarget
from tests.ui.conftest import publish
from tests.ui.fakes import MASTER_HOME_M


def test_drag_sets_the_target_and_the_slave_follows(ui, loop):
    start = np.asarray(publish(ui, loop)["slave"]["pose"]["position_m"])
    goal = MASTER_HOME_M + np.array([0.0, 0.03, 0.0])
    ui.gizmo.drag("start", 1, MASTER_HOME_M, (1, 0, 0, 0))
    ui.gizmo.drag("update", 1, goal, (1, 0, 0, 0))
    assert isinstance(loop.sent[-1], SetMasterTarget)
    snap = publish(ui, loop, 500)
    np.testing.assert_allclose(snap["master"]["target"]["position_m"], goal)
    moved = np.asarray(snap["slave"]["pose"]["position_m"]) - start
    assert np.linalg.norm(moved) > 0.005


def test_gizmo_is_not_moved_under_the_operators_hand(ui, loop):
    ui.gizmo.drag("start", 1, MASTER_HOME_M, (1, 0, 0, 0))
    ui.gizmo.controls.position = MASTER_HOME_M + 0.01  # the browser moved it; the loop has not heard yet
    loop.world.target = MASTER_HOME_M - 0.02
    publish(ui, loop)
    np.testing.assert_allclose(ui.gizmo.controls.position, MASTER_HOME_M + 0.01)


def test_gizmo_follows_the_loop_when_nobody_drags(ui, loop):
    loop.send(SetMasterTarget(tuple(MASTER_HOME_M + 0.02)))
    publish(ui, loop)
    np.testing.assert_allclose(ui.gizmo.controls.position, MASTER_HOME_M + 0.02)
    loop.send(Reset())
    publish(ui, loop)
    np.testing.assert_allclose(ui.gizmo.controls.position, MASTER_HOME_M)


def test_drag_end_does_not_snap_back_to_a_stale_target(ui, loop):
    stale = publish(ui, loop)
    goal = MASTER_HOME_M + np.array([0.0, 0.0, 0.02])
    ui.gizmo.drag("start", 1, MASTER_HOME_M, (1, 0, 0, 0))
    ui.gizmo.drag("end", 1, goal, (1, 0, 0, 0))
    ui.gizmo.controls.position = goal
    ui.publish(stale)  # taken before the last target arrived
    np.testing.assert_allclose(ui.gizmo.controls.position, goal)


def test_force_feedback_holds_the_handle_back_from_the_gizmo(ui, loop):
    goal = MASTER_HOME_M - np.array([0.0, 0.0, 0.2])
    ui.gizmo.drag("start", 1, MASTER_HOME_M, (1, 0, 0, 0))
    ui.gizmo.drag("update", 1, goal, (1, 0, 0, 0))
    snap = publish(ui, loop, 1500)
    handle = np.asarray(snap["master"]["pose"]["position_m"])
    assert handle[2] - goal[2] > 0.002  # pushed back up by the displayed force
    assert ui.scene.hand_offset.visible


def test_the_gizmo_translates_only_until_rotation_is_asked_for(ui):
    """A first drag cannot turn the handle by catching a rotation ring: the rings are off until the panel's
    'Rotate the handle too' is ticked, and off again when it is cleared."""
    assert ui.gizmo.controls.disable_rotations and not ui.gizmo.rotation_allowed
    assert ui.rotate.value is False
    ui.rotate.value = True
    ui.gizmo.allow_rotation(True)  # what the checkbox's callback does
    assert not ui.gizmo.controls.disable_rotations and ui.gizmo.rotation_allowed
    ui.gizmo.allow_rotation(False)
    assert ui.gizmo.controls.disable_rotations


def test_the_f_min_slider_says_how_the_layer_lets_go(ui):
    """The minimum force holds the tool on the tissue while the operator pulls away: the slider says when
    it lets go."""
    hint = ui.panel.f_min.hint
    assert "lets go" in hint and "2 mm" in hint and "clutch" in hint


def test_one_browser_drives_at_a_time(ui, loop):
    """Browser 2 grabbing while browser 1 holds the gizmo moves nothing and is told who drives; once browser
    1 lets go, browser 2's grab makes it the driver and browser 1 is told."""
    told = []
    ui.gizmo.on_refused = lambda who, driver: told.append(("refused", who, driver))
    ui.gizmo.on_driver = lambda previous, new: told.append(("driver", previous, new))
    a, b = MASTER_HOME_M + np.array([0.0, 0.02, 0.0]), MASTER_HOME_M - np.array([0.0, 0.02, 0.0])
    ui.gizmo.drag("start", 1, MASTER_HOME_M, (1, 0, 0, 0))
    ui.gizmo.drag("update", 1, a, (1, 0, 0, 0))
    sent = len(loop.sent)
    ui.gizmo.drag("start", 2, MASTER_HOME_M, (1, 0, 0, 0))
    ui.gizmo.drag("update", 2, b, (1, 0, 0, 0))
    assert len(loop.sent) == sent and ui.gizmo.driver == 1  # browser 2 moved nothing
    assert ("refused", 2, 1) in told
    ui.gizmo.drag("update", 1, a + 0.001, (1, 0, 0, 0))
    assert len(loop.sent) == sent + 1
    ui.gizmo.drag("end", 1, a + 0.001, (1, 0, 0, 0))
    ui.gizmo.drag("start", 2, a, (1, 0, 0, 0))
    ui.gizmo.drag("update", 2, b, (1, 0, 0, 0))
    assert ui.gizmo.driver == 2 and ("driver", 1, 2) in told
    np.testing.assert_allclose(loop.sent[-1].position_m, b)
    ui.gizmo.forget(2)  # browser 2 left: nobody drives, nobody holds the gizmo
    assert ui.gizmo.driver is None and not ui.gizmo.dragging
    np.testing.assert_allclose(publish(ui, loop, 100)["master"]["target"]["position_m"], b, atol=1e-9)
