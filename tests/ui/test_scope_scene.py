"""The camera arm in the scene: its trocar ring beside the instrument's, the scope's shaft posed at the lens
from each snapshot, hidden for a snapshot without a camera."""

import numpy as np

from console.kinematics.scope import LIVE_SCOPE
from console.sim import commands as cmd
from console.sim.world import World
from tests.ui.conftest import publish


def test_the_scope_is_hidden_without_a_camera_in_the_snapshot(ui, loop):
    snap = publish(ui, loop)
    assert "camera" not in snap
    assert not ui.scene.scope.visible


def test_the_scope_shaft_follows_the_camera_arm(ui):
    w = World()
    ui.scene.update(w.snapshot())
    assert ui.scene.scope.visible
    lens = np.asarray(w.snapshot()["camera"]["pose"]["position_m"])
    np.testing.assert_allclose(ui.scene.scope_shaft.position, lens, atol=1e-9)
    w.handle(cmd.SetCamera({"joints": {"pan_rad": 0.2, "insertion_m": 0.08}}))
    for _ in range(1000):
        w.step()
    snap = w.snapshot()
    ui.scene.update(snap)
    lens = np.asarray(snap["camera"]["pose"]["position_m"])
    np.testing.assert_allclose(ui.scene.scope_shaft.position, lens, atol=1e-9)
    # The shaft's axis (its z) runs from the lens back through the scope's trocar.
    R = _matrix(ui.scene.scope_shaft.wxyz)
    trocar = LIVE_SCOPE.T_fulcrum_trocar[:3, 3]
    np.testing.assert_allclose(lens - 0.08 * R[:, 2], trocar, atol=1e-6)


def _matrix(wxyz) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3(np.asarray(wxyz, dtype=float)).as_matrix()
