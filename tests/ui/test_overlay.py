"""A registration's overlay: its targets appear in every browser's scene, hide with the checkbox, and go."""

import numpy as np

from console.api.registrations import Overlay
from console.ui.overlay import ROOT, OverlayLayer
from console.ui.scene import FULCRUM
from tests.ui.wsclient import RawClient


def _overlay() -> Overlay:
    tri = (np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.0, 0.01, 0.1]]), np.array([[0, 1, 2]]))
    return Overlay("overlay-abc", "abc", {"tumour": tri, "vessel": tri}, tri, inlier_rmse_mm=0.6, tre_mm=0.8)


def test_the_overlay_nodes_reach_the_browser_outside_the_fulcrum_and_leave_on_removal(server):
    layer = OverlayLayer(server, container=server.gui.add_folder("Reconstruction"))
    with RawClient(server) as c:
        layer("overlay-abc", _overlay())
        base = f"{ROOT}/overlay-abc"
        assert not base.startswith(FULCRUM)  # the operator's view hides /fulcrum, not this
        names = {f"{base}/tumour", f"{base}/vessel", f"{base}/surface", f"{base}/residual"}
        assert c.wait_for(lambda c: names <= {m.get("name") for m in c.messages()})
        meshes = [m for m in c.messages() if m["type"] == "MeshMessage" and m["name"] != f"{base}/surface"]
        assert len(meshes) == 2 and all(m["props"]["opacity"] < 1 for m in meshes)  # translucent
        assert c.wait_for(lambda c: "inlier RMSE 0.60 mm, TRE 0.8 mm" in c.texts())

        layer.shown.value = False  # the checkbox
        assert c.wait_for(lambda c: any(
            m["type"] == "SetSceneNodeVisibilityMessage" and m["name"] == base and not m["visible"]
            for m in c.messages()
        ))  # fmt: skip
        layer("overlay-abc", None)
        assert c.wait_for(lambda c: any(
            m["type"] == "RemoveSceneNodeMessage" and m["name"] == base for m in c.messages()
        ))  # fmt: skip
        assert not layer.frames


def test_a_picked_target_points_the_scope_at_it(server):
    from console.sim import commands as cmd
    from console.sim.world import World
    from console.teleop.controllers import CONTROLLERS
    from console.ui import ConsoleUI
    from tests.ui.fakes import InlineLoop

    loop = InlineLoop(World())
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    try:
        ui.show_overlay("overlay-abc", None)  # no overlay yet: nothing to aim at
        layer = ui.overlay
        assert layer is not None
        tri = (
            np.array([[0.01, 0.005, 0.11], [0.012, 0.005, 0.11], [0.01, 0.007, 0.11]]),
            np.array([[0, 1, 2]]),
        )
        layer.show(Overlay("overlay-abc", "abc", {"tumour": tri}, tri, inlier_rmse_mm=0.6))
        point = layer.centroids["tumour"]
        ui._look_at(point, None)  # what the "Point the scope at the target" button does
        camera = loop.world.camera_json()
        assert camera["mode"] == "look_at" and np.allclose(camera["look_at_m"], point)
        loop.run(3000)
        assert loop.world.camera_json()["pointing_error_deg"] < 1.0
        loop.call(cmd.SetCamera({"mode": "fixed"}))
    finally:
        ui.stop()


def test_the_tissue_turns_translucent_while_an_overlay_shows_in_the_lab_and_operator_views(server):
    from console.sim.world import World
    from console.teleop.controllers import CONTROLLERS
    from console.ui import ConsoleUI, layout
    from tests.ui.fakes import InlineLoop

    ui = ConsoleUI(server, InlineLoop(World()), controllers=CONTROLLERS)
    try:
        ui.scene.update(ui.loop.snapshot())  # the tissue drawn
        opacity = lambda scene: scene._tissue_mesh.opacity  # noqa: E731
        assert opacity(ui.scene) is None  # opaque
        ui.show_overlay("overlay-abc", _overlay())
        assert ui.scene.see_through and opacity(ui.scene) == layout.TISSUE_SEE_THROUGH_OPACITY
        assert ui.operator.see_through  # a browser switching to the operator's view draws it so too
        ui.overlay.set_visible(False)
        assert not ui.scene.see_through and opacity(ui.scene) is None
        ui.overlay.set_visible(True)
        ui.show_overlay("overlay-abc", None)
        assert not ui.scene.see_through and not ui.operator.see_through
    finally:
        ui.stop()


def test_a_target_becomes_a_waypoint_where_the_line_from_the_trocar_meets_the_tissue(server):
    from console.sim.world import World
    from console.teleop.controllers import CONTROLLERS
    from console.ui import ConsoleUI
    from tests.ui.fakes import InlineLoop

    ui = ConsoleUI(server, InlineLoop(World()), controllers=CONTROLLERS)
    try:
        ui.scene.update(ui.loop.snapshot())  # the tissue drawn: the default bump, its top at z = 0.112 m
        under = np.array([0.004, -0.003, 0.14])  # a target under the tissue
        point = ui.supervisory.add_over(under)
        assert point is not None and len(ui.supervisory.points) == 1
        # where the line from the trocar meets the tissue, lifted 1 mm along the surface's normal
        assert np.linalg.norm(np.cross(point, under)) / np.linalg.norm(under) < 1e-4
        assert 0.105 < point[2] < 0.112  # on the tissue, a pick's lift above it
        wp = ui.supervisory.waypoints()
        assert np.allclose(wp[0]["position_m"], point)
        assert ui.supervisory.add_over(np.array([0.4, 0.0, 0.001])) is None  # the line misses the tissue
        assert len(ui.supervisory.points) == 1
    finally:
        ui.stop()
