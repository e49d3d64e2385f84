"""The scene: machines posed from snapshots, forces as arrows, tissue and shell, labels, surfaces."""

import numpy as np
import pytest
import viser

from console.sim.commands import SetMasterTarget
from console.ui import layout
from console.ui.scene import MODE_TEXT, mode_text
from tests.ui.conftest import publish
from tests.ui.fakes import MASTER_HOME_M


def press_into_tissue(ui, loop, depth_m: float = 0.2) -> dict:
    # Down for the operator is -z of the master base; scaled by 1/3 this pushes the tool into the tissue.
    loop.send(SetMasterTarget(tuple(MASTER_HOME_M - np.array([0.0, 0.0, depth_m]))))
    return publish(ui, loop, 1500)


def test_both_machines_have_bodies_and_follow_the_joints(ui, loop):
    assert len(ui.scene.master.bodies) >= 2 and len(ui.scene.slave.bodies) >= 2
    handles = ui.scene._bodies["slave"]
    before = {k: h.position.copy() for k, h in handles.items()}
    press_into_tissue(ui, loop)
    moved = [k for k, h in handles.items() if np.linalg.norm(h.position - before[k]) > 1e-3]
    assert moved, "no slave body moved when the tool did"


def test_the_kinematic_models_are_used_when_present(ui):
    pytest.importorskip("console.kinematics.slave")
    assert ui.scene.slave.from_kinematics and ui.scene.master.from_kinematics
    assert {"tool_arm", "platform"} <= set(ui.scene.slave.bodies)
    assert "stylus" in ui.scene.master.bodies


def test_contact_force_arrow_starts_at_the_tip_and_scales_with_the_force(ui, loop):
    publish(ui, loop)
    assert not ui.scene.force_env.visible  # free space: no arrow
    snap = press_into_tissue(ui, loop)
    f = np.asarray(snap["forces"]["environment_n"])
    assert np.linalg.norm(f) > 0.5
    start, end = ui.scene.force_env.points[0]
    side = start - np.asarray(snap["slave"]["pose"]["position_m"])
    # Beside the tip, across the force (out of the tool shaft it pushes along), and labelled with its size.
    assert np.linalg.norm(side) == pytest.approx(layout.FORCE_ARROW_OFFSET_M, abs=1e-6)
    assert abs(side @ f) < 1e-6 * np.linalg.norm(f)
    np.testing.assert_allclose(end - start, layout.FORCE_ARROW_M_PER_N * f, atol=1e-6)
    assert (
        ui.scene.force_env_label.visible
        and ui.scene.force_env_label.text == f"{np.linalg.norm(f):.2f} N on tissue"
    )


def test_displayed_force_arrow_sits_at_the_master_handle(ui, loop):
    snap = press_into_tissue(ui, loop)
    assert ui.scene.force_feedback.visible
    start, end = ui.scene.force_feedback.points[0]
    side = start - np.asarray(snap["master"]["pose"]["position_m"])
    assert np.linalg.norm(side) == pytest.approx(layout.FORCE_ARROW_OFFSET_M, abs=1e-6)
    # The operator feels the tissue push back: up, against the hand pushing down.
    assert end[2] > start[2]


def test_safety_shell_lights_up_when_the_bound_acts(ui, loop):
    press_into_tissue(ui, loop, depth_m=0.02)
    assert ui.scene._shell.visible
    assert tuple(ui.scene._shell.color) == layout.COLOR_SHELL_IDLE
    snap = press_into_tissue(ui, loop, depth_m=0.3)
    assert snap["safety"]["active"]
    assert tuple(ui.scene._shell.color) == layout.COLOR_SHELL_ACTIVE
    ui.panel.safety_enabled.value = False
    publish(ui, loop)
    assert not ui.scene._shell.visible


def test_tissue_patch_lies_where_the_world_says(ui, loop):
    publish(ui, loop)
    z = ui.scene.tissue_patch.vertices[:, 2]
    np.testing.assert_allclose(z, 0.12, atol=1e-6)  # the fake world's plane, fulcrum frame
    assert isinstance(ui.scene._tissue_mesh, viser.MeshHandle)


@pytest.mark.parametrize("mode", sorted(MODE_TEXT))
def test_every_operating_state_has_a_label(mode):
    assert mode_text(mode)


def test_show_surface_updates_in_place_and_takes_vertex_colours(ui):
    v = np.random.default_rng(0).random((30, 3)).astype(np.float32) * 0.05
    f = np.array([[i, i + 1, i + 2] for i in range(28)])
    a = ui.show_surface("recon", v, f)
    b = ui.show_surface("recon", v + 0.01, f)
    assert a is b  # same topology, one colour: only the vertices went out
    np.testing.assert_allclose(b.vertices, v + 0.01, atol=1e-7)
    c = ui.show_surface("recon", v, f, colors=np.full((30, 3), 200, np.uint8), T_world_mesh=np.eye(4))
    assert c is not a and isinstance(c, viser.GlbHandle)
    ui.remove_surface("recon")
    assert "recon" not in ui.scene.surfaces


def test_show_surface_checks_shapes(ui):
    with pytest.raises(AssertionError):
        ui.show_surface("bad", np.zeros((4, 2)), np.zeros((1, 3), int))
