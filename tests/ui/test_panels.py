"""The control panel: every widget changes the running loop, shows what the loop runs, and never echoes."""

import time

import pytest

from console.sim.commands import Clutch, EStop, PatchConfig, Reset
from console.ui import bindings
from console.ui.gains import gains_schema
from tests.ui.conftest import publish
from tests.ui.fakes import registry


def patches(loop) -> list[dict]:
    return [c.patch for c in loop.sent if isinstance(c, PatchConfig)]


def test_dropdown_lists_every_controller_in_the_registry(ui):
    assert set(ui.panel.controller.options) == set(registry())


def test_gain_widgets_follow_the_chosen_controllers_schema(ui, loop):
    for name, spec in registry().items():
        ui.panel.controller.value = name
        assert loop.world.config.controller == name
        publish(ui, loop)
        schema = gains_schema(spec)
        assert set(ui.panel.gains.sliders) == {g.name for g in schema}
        for g in schema:
            widget = ui.panel.gains.sliders[g.name]
            assert widget.value == pytest.approx(g.default)
            if g.unit not in ("", "1"):
                assert f"({g.unit})" in widget.label


def test_gain_change_patches_the_running_loop(ui, loop):
    spec = next(iter(registry()[loop.world.config.controller].gains_schema))
    value = spec.min + 0.25 * (spec.max - spec.min)
    ui.panel.gains.sliders[spec.name].value = value
    assert loop.world.config.gains[spec.name] == pytest.approx(value)


def test_linked_delay_sets_both_directions_and_both_sliders(ui, loop):
    ui.panel.delay_forward.value = 120
    assert (loop.world.config.delay_ms.forward, loop.world.config.delay_ms.backward) == (120, 120)
    publish(ui, loop)
    assert ui.panel.delay_backward.value == 120


def test_unlinked_delays_differ(ui, loop):
    ui.panel.delay_linked.value = False
    ui.panel.delay_forward.value = 50
    ui.panel.delay_backward.value = 300
    cfg = loop.world.config
    assert (cfg.delay_ms.forward, cfg.delay_ms.backward, cfg.delay_linked) == (50, 300, False)


@pytest.mark.parametrize(
    ("widget", "value", "path", "expected"),
    [
        ("loss", 12.5, ("loss",), 0.125),  # percent in the GUI, a fraction in the config
        ("jitter", 4.5, ("jitter_ms",), 4.5),
        ("scale", 0.5, ("scale",), 0.5),
        ("f_max", 12.0, ("safety", "f_max_n"), 12.0),
        ("stiffness", 2500.0, ("tissue", "stiffness_n_per_m"), 2500.0),
        ("safety_enabled", False, ("safety", "enabled"), False),
        ("tdpa", True, ("tdpa",), True),
    ],
)
def test_each_control_patches_its_config_field_in_si_units(ui, loop, widget, value, path, expected):
    getattr(ui.panel, widget).value = value
    assert bindings.get_path(loop.world.config.to_json(), path) == pytest.approx(expected)


def test_rejected_patch_is_reported_and_the_widget_shows_the_loops_value(ui, loop):
    ui.panel.f_min.value = 10.0  # above F_max (5 N): the loop refuses it
    assert ui.bindings.last_error[0] == "safety.f_min_n"
    assert loop.world.config.safety.f_min_n == 0.5
    publish(ui, loop)
    assert ui.panel.f_min.value == pytest.approx(0.5)


def test_a_change_made_elsewhere_shows_without_being_sent_back(ui, loop):
    loop.call(PatchConfig({"delay_ms": {"forward": 333}, "safety": {"f_max_n": 9.0}, "controller": "wave"}))
    before = len(loop.sent)
    publish(ui, loop)
    assert ui.panel.delay_forward.value == 333
    assert ui.panel.delay_backward.value == 333
    assert ui.panel.f_max.value == pytest.approx(9.0)
    assert ui.panel.controller.value == "wave"
    assert set(ui.panel.gains.sliders) == {g.name for g in registry()["wave"].gains_schema}
    assert len(loop.sent) == before  # the publisher set the widgets quietly: no command echoed


def test_a_stale_snapshot_does_not_yank_back_a_value_just_sent(ui, loop):
    stale = loop.snapshot()
    ui.panel.delay_forward.value = 700
    ui.publish(stale)  # a snapshot taken before the loop applied the patch
    assert ui.panel.delay_forward.value == 700
    publish(ui, loop)
    assert ui.panel.delay_forward.value == 700


def test_a_browser_value_whose_callback_has_not_run_is_left_alone(ui, loop, monkeypatch):
    widget = ui.panel.jitter
    # What viser does on a browser message before the callback runs on its pool.
    widget._impl.value = 9.0
    widget._impl.update_timestamp = time.time()
    publish(ui, loop)
    assert widget.value == 9.0
    monkeypatch.setattr(bindings, "PENDING_S", 0.0)  # the callback never came: the loop's value wins
    publish(ui, loop)
    assert widget.value == 0.0


def test_racing_events_send_the_latest_value_last(ui, loop):
    widget = ui.panel.delay_forward
    binding = next(b for b in ui.bindings._bindings if b.handle is widget)
    widget._impl.value = 400  # two browser events arrived; their callbacks run late, in any order
    ui.bindings.send(binding, None)
    ui.bindings.send(binding, None)
    assert loop.world.config.delay_ms.forward == 400


def test_run_buttons_pause_start_and_reset(ui, loop):
    ui.panel.run_group.value = "Pause"
    assert loop.world.config.running is False
    publish(ui, loop)
    assert ui.panel.run_group.options[0] == "Start"
    ui.panel.run_group.value = "Start"
    assert loop.world.config.running is True
    ui.panel.run_group.value = "Reset"
    assert isinstance(loop.sent[-1], Reset)


def test_estop_latches_and_the_state_shows(ui, loop):
    ui.panel.estop.value = True
    assert isinstance(loop.sent[-1], EStop)
    publish(ui, loop)
    assert "E-STOP" in ui.status.markdown.content
    assert ui.scene.mode_label.text == "E-STOP"


def test_clutch_button_presses_then_releases(ui, loop):
    ui.panel.clutch.value = True
    assert loop.sent[-1] == Clutch(engaged=False)
    publish(ui, loop)
    assert "Release" in ui.panel.clutch.label
    ui.panel.clutch.value = True
    assert loop.sent[-1] == Clutch(engaged=True)
    publish(ui, loop)
    assert loop.world.mode == "following"
