"""The Palpation tab over the real World: the heat map follows the frames the master receives, the colour
bar's range, the stiffness map in the tab and on the tissue, the scene dropdown and Reveal, the no-scene
note."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from matplotlib import colormaps

from console.sim import commands as cmd
from console.sim.orientation import R_FULCRUM_MASTER
from console.sim.world import World
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from console.ui import tactile_view as tv
from console.ui.bindings import ConfigBindings
from console.ui.palpation_panel import BAR_WINDOW_S, NO_SCENE_NOTE, PalpationPanel
from tests.ui.fakes import InlineLoop

#: The single-inclusion scene's inclusion, in the patch frame (x, y): 4 mm, -3 mm off the centre.
OVER_INCLUSION_M = np.array([0.004, -0.003, 0.0])
DOWN = np.array([0.0, 0.0, -1.0])  # master frame


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def world_ui(server):
    loop = InlineLoop(World())
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    ui.palpation.clock = Clock()
    yield ui, loop
    ui.stop()


def _press(ui, loop, seconds: float, frames_every_s: float = 0.1):
    """The hand over the inclusion and down (25 mm/s, up to 50 mm), publishing a frame every
    ``frames_every_s`` of loop time, the panel's clock with it; yields after each frame."""
    w = loop.world
    home = w.master.position_m.copy()
    over = home + R_FULCRUM_MASTER.T @ OVER_INCLUSION_M / w.config.scale
    dt = w.params.dt_s
    every = round(frames_every_s / dt)
    for k in range(round(seconds / dt)):
        w.set_target(over + DOWN * min(0.025 * k * dt, 0.05))
        w.step()
        if (k + 1) % every == 0:
            ui.palpation.clock.t += frames_every_s
            ui.publish(w.snapshot())
            yield w


def _scene(ui, loop, scene: str = "single-inclusion") -> None:
    ui.palpation.scene.value = scene  # the dropdown, as a browser sets it
    ui.publish(loop.snapshot())


def test_without_a_scene_the_tab_says_how_to_set_one(world_ui):
    ui, _loop = world_ui
    p = ui.palpation
    assert p.note.visible and p.note.content == NO_SCENE_NOTE
    assert not p.pressure.visible and not p.map_image.visible and not p.reveal.visible
    assert p.painted.cells is None


def test_the_dropdown_sends_set_tissue_scene_and_the_tab_shows_the_frames(world_ui):
    ui, loop = world_ui
    _scene(ui, loop)
    sent = [c for c in loop.sent if isinstance(c, cmd.SetTissueScene)]
    assert [c.patch for c in sent] == [{"scene": "single-inclusion"}]
    p = ui.palpation
    assert not p.note.visible and p.pressure.visible and p.map_image.visible
    assert "No frame" in p.readout.content
    ui.palpation.scene.value = "default"
    ui.publish(loop.snapshot())
    assert p.note.visible and not p.pressure.visible and loop.world.palpation is None


def test_a_random_scene_gets_a_seed_and_reveal_shows_it(world_ui):
    ui, loop = world_ui
    _scene(ui, loop, "random")
    (sent,) = [c for c in loop.sent if isinstance(c, cmd.SetTissueScene)]
    assert sent.patch["scene"] == "random" and isinstance(sent.patch["seed"], int)
    p = ui.palpation
    assert p.reveal.visible and loop.world.palpation.revealed is False
    assert p.bindings.call(cmd.SetTissueScene({"reveal": True}), None)  # what the button sends
    ui.publish(loop.snapshot())
    assert loop.world.palpation.revealed and not p.reveal.visible


def test_a_refused_scene_is_said_and_the_dropdown_goes_back(server):
    loop = InlineLoop()  # a world without palpation: it refuses the command
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    p = ui.palpation
    p.clock = Clock()
    assert not p.choose("vessel")
    assert ui.bindings.last_error is not None
    p.scene.value = "vessel"
    p.clock.t += 2.0  # past the pending time: the loop's scene shows again
    ui.publish(loop.snapshot())
    assert p.scene.value == "default"
    ui.stop()


def test_the_heat_map_changes_while_the_tool_presses_over_the_inclusion(world_ui):
    ui, loop = world_ui
    _scene(ui, loop)
    p = ui.palpation
    pictures, peaks = [], []
    for _w in _press(ui, loop, 2.5, frames_every_s=0.25):
        pictures.append(np.array(p.pressure.image))
        peaks.append(p.peak_kpa)
    assert pictures[-1].shape == (8 * tv.HEAT_PIXELS_PER_TAXEL, 8 * tv.HEAT_PIXELS_PER_TAXEL, 3)
    assert peaks[-1] > 5.0 and peaks[-1] > peaks[2]  # kPa: pressing harder
    changed = [not np.array_equal(a, b) for a, b in itertools.pairwise(pictures[2:])]
    assert all(changed), changed
    assert "peak" in p.readout.content and "ms old" in p.readout.content


def test_the_heat_map_is_not_resent_for_the_same_frame(world_ui):
    ui, loop = world_ui
    _scene(ui, loop)
    p = ui.palpation
    for _w in _press(ui, loop, 0.6):
        pass
    loop.world.handle(cmd.PatchConfig({"running": False}))
    p.clock.t += 0.5
    ui.publish(loop.snapshot())  # the last frame, had the rate held it back
    drawn = p.frames_drawn
    assert drawn > 0
    for _ in range(3):
        p.clock.t += 0.5
        ui.publish(loop.snapshot())
    assert p.frames_drawn == drawn


def test_the_colour_bar_spans_zero_to_a_round_top_above_the_peak(world_ui):
    ui, loop = world_ui
    _scene(ui, loop)
    p = ui.palpation
    assert p.top_kpa == tv.MIN_TOP_KPA
    for _w in _press(ui, loop, 2.5):
        assert p.top_kpa >= p.peak_kpa
    assert p.bar_text.content == f"0 kPa (dark) to {p.top_kpa:g} kPa (bright)"
    inferno = colormaps[tv.PRESSURE_COLORMAP]
    bar = tv.color_bar()
    np.testing.assert_allclose(bar[0, 0], np.array(inferno(0.0)[:3]) * 255, atol=1.0)
    np.testing.assert_allclose(bar[0, -1], np.array(inferno(1.0)[:3]) * 255, atol=1.0)


def test_the_colour_bar_comes_down_a_while_after_a_hard_press(server):
    loop = InlineLoop()
    p = PalpationPanel(server, ConfigBindings(server, loop), loop)
    p.clock = Clock()
    scene = {"scene": "uniform", "revealed": True, "patch": {"origin_m": [0.0, 0.0, 0.112]}}
    tissue = {"revision": 1, "palpation": scene}

    def show(peak_kpa: float, at_s: float) -> None:
        p.clock.t = at_s
        frame = np.zeros((8, 8))
        frame[4, 4] = peak_kpa
        p.sync({"tissue": tissue, "tactile": {"pressure_kpa": frame.tolist(), "time_s": at_s, "age_ms": 0.0}})

    show(37.0, 0.0)
    assert p.top_kpa == 50.0 and "50 kPa" in p.bar_text.content
    show(8.0, 1.0)
    assert p.top_kpa == 50.0  # the hard press is still within the window
    show(8.0, 1.0 + BAR_WINDOW_S)
    assert p.top_kpa == 10.0 and p.bar_text.content == "0 kPa (dark) to 10 kPa (bright)"


@pytest.mark.parametrize(
    ("peak", "top"),
    [(0.0, 5.0), (4.9, 5.0), (5.0, 5.0), (5.1, 10.0), (14.5, 20.0), (20.0, 20.0), (37.0, 50.0)],
)
def test_the_colour_bar_top_is_one_two_or_five_times_a_power_of_ten(peak, top):
    assert tv.nice_top_kpa(peak) == pytest.approx(top)


def test_the_heat_map_is_dark_at_zero_and_bright_at_the_top():
    frame = np.zeros((8, 8))
    frame[2, 5] = 20.0
    image = tv.heat_map(frame, 20.0)
    n = tv.HEAT_PIXELS_PER_TAXEL
    inferno = colormaps[tv.PRESSURE_COLORMAP]
    np.testing.assert_allclose(image[2 * n + 1, 5 * n + 1], np.array(inferno(1.0)[:3]) * 255, atol=1.0)
    np.testing.assert_allclose(image[0, 0], np.array(inferno(0.0)[:3]) * 255, atol=1.0)


def test_the_stiffness_map_shows_and_is_painted_on_the_tissue_after_presses(world_ui):
    ui, loop = world_ui
    _scene(ui, loop)
    p = ui.palpation
    assert p.painted.count == 0
    for _w in _press(ui, loop, 2.5):
        pass
    m = loop.world.handle(cmd.ReadTactileMap())
    assert 0 < p.painted.count <= m["cells_pressed"]  # the map as of its last refresh
    assert p.painted.cells is not None and p.painted.cells.name == f"{tv.TACTILE_MAP}/cells"
    positions = np.asarray(p.painted.cells.batched_positions)
    origin = np.asarray(loop.world.palpation.tissue_json()["patch"]["origin_m"])
    np.testing.assert_allclose(positions[:, 2], origin[2] - tv.MAP_LIFT_M, atol=1e-6)
    # The cells pressed lie around the inclusion, where the tool went.
    centre = positions[:, :2].mean(axis=0) - origin[:2]
    np.testing.assert_allclose(centre, OVER_INCLUSION_M[:2], atol=2.5e-3)
    assert "cells of 1 mm pressed" in p.map_text.content
    assert np.asarray(p.map_image.image).shape[0] == len(m["x_m"]) * 8
    ui.palpation.scene.value = "default"
    ui.publish(loop.snapshot())
    assert p.painted.cells is None
