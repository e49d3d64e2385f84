"""The palpation scene in the loop: the slave feels the integral of the pressure, the master receives the
slave's taxel frames one backward delay later, and without a scene nothing changes."""

from __future__ import annotations

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.liveconfig import ConfigError
from console.sim.world import World
from console.sim.world_snapshot import tissue_json

DOWN = np.array([0.0, 0.0, -1.0])


def _press(w: World, seconds: float, sink=None) -> None:
    """The hand goes down at 25 mm/s (master frame) onto the tissue, up to 50 mm (17 mm at the slave)."""
    home = w.master.position_m.copy()
    for k in range(round(seconds / w.params.dt_s)):
        w.set_target(home + DOWN * min(0.025 * k * w.params.dt_s, 0.05))
        w.step()
        if sink is not None:
            sink(w)


def _world(backward_ms: float = 50.0) -> World:
    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 20, "backward": backward_ms}}))
    w.handle(cmd.SetTissueScene({"scene": "single-inclusion"}))
    return w


def test_the_slave_feels_the_integral_of_the_pressure():
    w = _world()
    _press(w, 2.5)
    pr = w.palpation.last_press
    face = w.palpation.array.face
    assert pr.force_n > 0.5, pr.force_n  # in contact, pressing
    np.testing.assert_allclose(w.f_tissue, [0.0, 0.0, -pr.force_n])
    assert pr.force_n == pytest.approx(pr.pressure_pa.sum() * face.cell_area_m2, rel=1e-12)
    assert w.snapshot()["safety"]["normal_force_n"] == pytest.approx(pr.force_n)


@pytest.mark.parametrize("backward_ms", [0.0, 50.0])
def test_the_master_receives_the_slaves_frames_one_backward_delay_later(backward_ms):
    w = _world(backward_ms)
    d = round(backward_ms * 1e-3 / w.params.dt_s)
    sent: list[np.ndarray] = []
    received: list[np.ndarray] = []

    def sink(world):
        sent.append(world.palpation.sent.copy())
        received.append(world.palpation.received.copy())

    _press(w, 2.5, sink)
    sent_a, received_a = np.array(sent), np.array(received)
    assert np.isinf(received_a[:d, -1]).all()  # nothing before the first frame arrives
    np.testing.assert_array_equal(received_a[d:], sent_a[: len(sent_a) - d])
    assert received_a[-1, :-1].max() > 1.0  # kPa: the frames carry a press
    snap = w.snapshot()["tactile"]
    assert np.array(snap["pressure_kpa"]).shape == (8, 8)
    assert snap["age_ms"] == pytest.approx(backward_ms, abs=1e-6)
    assert snap["time_s"] == pytest.approx(w.t_s - backward_ms * 1e-3, abs=1e-9)


def test_a_new_backward_delay_applies_to_the_frames_too():
    w = _world(20.0)
    _press(w, 0.5)
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 20, "backward": 120}}))
    _press(w, 0.5)
    assert w.snapshot()["tactile"]["age_ms"] == pytest.approx(120.0, abs=1e-6)


def test_a_reset_keeps_the_scene_and_the_default_scene_restores_the_tissue():
    w0 = World()
    default = tissue_json(w0)
    w = _world()
    _press(w, 0.3)
    w.handle(cmd.Reset(home=True))
    assert w.palpation is not None and w.snapshot()["tactile"]["time_s"] is None  # no frame arrived yet
    w.step()
    out = w.handle(cmd.SetTissueScene({"scene": "default"}))
    assert out["scene"] == "default" and w.palpation is None and "tactile" not in w.snapshot()
    assert {k: v for k, v in tissue_json(w).items() if k != "revision"} == {
        k: v for k, v in default.items() if k != "revision"
    }


def test_without_a_scene_the_world_has_no_tactile_loop():
    w = World()
    assert w.palpation is None and "tactile" not in w.snapshot()
    assert "palpation" not in w.snapshot()["tissue"]
    with pytest.raises(ValueError, match="no palpation scene"):
        w.handle(cmd.ReadTactileMap())


def test_a_hidden_scene_shows_no_inclusions_until_revealed():
    w = World()
    out = w.handle(cmd.SetTissueScene({"scene": "random", "seed": 7}))
    assert out["inclusions"] is None and out["reveal"] is False and out["seed"] is None
    assert w.snapshot()["tissue"]["palpation"]["inclusions"] is None
    out = w.handle(cmd.SetTissueScene({"reveal": True}))
    assert len(out["inclusions"]) == 1 and out["seed"] == 7


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"scene": "tumour"}, "scene"),
        ({"inclusions": [{"center_m": [0.05, 0, 0.005], "radii_m": [0.003] * 3, "stiffness_ratio": 2}]},
         "inclusions.0.center_m"),
        ({"inclusions": [{"center_m": [0, 0, 0.005], "radii_m": [0.003] * 3, "stiffness_ratio": 0.5}]},
         "inclusions.0.stiffness_ratio"),
        ({"scene": "vessel", "stiffness_n_per_m": -1.0}, "stiffness_n_per_m"),
        ({"reveal": True}, "reveal"),
        ({"scene": "random", "seed": -1}, "seed"),
        ({"depth": 3}, "depth"),
    ],
)  # fmt: skip
def test_a_bad_tissue_patch_is_refused_whole(patch, field):
    w = World()
    before = (w.tissue_revision, w.config.tissue.stiffness_n_per_m, w.surface)
    with pytest.raises(ConfigError) as err:
        w.handle(cmd.SetTissueScene(patch))
    assert err.value.field == field
    assert (w.tissue_revision, w.config.tissue.stiffness_n_per_m, w.surface) == before and w.palpation is None


def test_the_map_fills_where_the_tool_pressed():
    w = _world(0.0)
    _press(w, 2.5)
    m = w.handle(cmd.ReadTactileMap())
    ratio = np.array([[np.nan if v is None else v for v in row] for row in m["stiffness_ratio"]])
    assert m["cells_pressed"] > 50
    x = np.array(m["x_m"])
    pressed = np.argwhere(np.isfinite(ratio))
    # The tool pressed about the patch's centre: within the face's reach of it.
    assert np.abs(x[pressed]).max() <= 0.0065
    assert np.nanmax(ratio) > 1.1 and np.nanmin(ratio) == pytest.approx(1.0, abs=0.1)


def test_the_tactile_array_is_configurable_and_samples_at_its_rate():
    w = _world(0.0)
    out = w.handle(
        cmd.SetTissueScene({"tactile": {"rows": 4, "cols": 6, "rate_hz": 100.0, "noise_kpa": 0.0}})
    )
    assert (
        out["scene"] == "single-inclusion"
        and out["tactile"]["rows"] == 4
        and out["tactile"]["rate_hz"] == 100
    )
    stamps = []
    _press(w, 2.5, lambda world: stamps.append(float(world.palpation.received[-1])))
    frame = w.snapshot()["tactile"]
    assert np.array(frame["pressure_kpa"]).shape == (4, 6)
    new = np.unique([s for s in stamps if np.isfinite(s)])
    np.testing.assert_allclose(np.diff(new), 0.010, atol=1e-9)  # a frame every 10 ms
    # A new scene keeps the array; a bad array is refused whole.
    assert w.handle(cmd.SetTissueScene({"scene": "vessel"}))["tactile"]["cols"] == 6
    with pytest.raises(ConfigError) as err:
        w.handle(cmd.SetTissueScene({"scene": "uniform", "tactile": {"rate_hz": 0.0}}))
    assert err.value.field == "tactile.rate_hz" and w.palpation.scene == "vessel"
    with pytest.raises(ConfigError) as err:
        World().handle(cmd.SetTissueScene({"tactile": {"rows": 4}}))
    assert err.value.field == "tactile"
