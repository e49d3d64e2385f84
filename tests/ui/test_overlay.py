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
