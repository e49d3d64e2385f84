"""The console against a loop in its own process, watched by websocket clients standing in for browsers."""

import time

import numpy as np
import pytest
import viser

from console.sim.client import LoopClient
from console.sim.commands import PatchConfig, Reset
from console.ui import ConsoleUI
from console.ui.probe import ViewerProbe
from console.ui.scene import MASTER_BASE
from tests.ui.fakes import MASTER_HOME_M, registry

DELAY_LABEL = "Delay master→slave (ms)"


@pytest.fixture(scope="module")
def loop():
    with LoopClient(factory="tests.ui.fakes:FakeWorld") as client:
        yield client


@pytest.fixture(scope="module")
def console(loop):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry()).start()
    yield ui
    ui.stop()
    server.stop()


@pytest.fixture
def browsers(console, loop):
    loop.call(Reset())
    loop.call(PatchConfig({"delay_ms": {"forward": 0}, "delay_linked": True}))
    probes = [ViewerProbe(console.server.get_port()).start() for _ in range(2)]
    for p in probes:
        p.wait_for(lambda m: m["type"] == "GuiSliderMessage" and m["props"]["label"] == DELAY_LABEL)
    yield probes
    for p in probes:
        p.stop()


def value_update(uuid, value):
    def match(m: dict) -> bool:
        return m["type"] == "GuiUpdateMessage" and m["uuid"] == uuid and m["updates"].get("value") == value

    return match


def test_publisher_runs_at_the_scene_rate_and_stops(loop):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop, controllers=registry()).start()
    f0, t0 = ui.frames, time.perf_counter()
    time.sleep(2.0)
    rate = (ui.frames - f0) / (time.perf_counter() - t0)
    ui.stop()
    server.stop()
    # Never above the scene rate (the loop publishes 100 snapshots a second); a busy machine may slow it.
    assert 10 <= rate <= 51
    assert ui._thread is None and ui.errors == 0


def test_a_slider_moved_in_one_browser_changes_the_loop_and_shows_in_the_other(browsers, loop):
    a, b = browsers
    uuid = a.gui_uuid(DELAY_LABEL)
    t0 = time.perf_counter()
    a.set_value(uuid, 240)
    loop.wait_snapshot(lambda s: s["config"]["delay_ms"] == {"forward": 240, "backward": 240})
    b.wait_for(value_update(uuid, 240), since=t0)
    backward = b.gui_uuid("Delay slave→master (ms)")
    a.wait_for(value_update(backward, 240), since=t0)  # linked: the other direction follows everywhere


def test_a_change_from_the_api_shows_in_every_browser(browsers, loop):
    t0 = time.perf_counter()
    loop.call(PatchConfig({"delay_ms": {"forward": 410}}))
    for probe in browsers:
        probe.wait_for(value_update(probe.gui_uuid(DELAY_LABEL), 410), since=t0)


def test_a_rejected_change_is_told_to_that_browser(browsers, loop):
    a, b = browsers
    t0 = time.perf_counter()
    a.set_value(a.gui_uuid("F_min: keep contact (N)"), 30.0)  # above F_max: refused
    a.wait_for(lambda m: m["type"] == "NotificationShowMessage" and "f_min" in m["props"]["title"], since=t0)
    time.sleep(0.2)
    assert not b.find(
        lambda m: m["type"] == "NotificationShowMessage" and "f_min" in m["props"]["title"], since=t0
    )
    assert loop.snapshot()["config"]["safety"]["f_min_n"] == pytest.approx(0.5)


def test_dragging_the_gizmo_in_a_browser_moves_the_slave(browsers, loop):
    a, _ = browsers
    start = np.asarray(loop.snapshot()["slave"]["pose"]["position_m"])
    path = [MASTER_HOME_M + np.array([0.0, 0.004 * i, 0.0]) for i in range(1, 11)]
    a.drag(f"{MASTER_BASE}/operator_target", path)
    # The drag's last point reaches the loop and the slave follows it by more than a centimetre (on a busy
    # machine the slave may pass 1 cm while the last points are still on their way).
    snap = loop.wait_snapshot(
        lambda s: (
            np.linalg.norm(np.asarray(s["slave"]["pose"]["position_m"]) - start) > 0.01
            and np.allclose(s["master"]["target"]["position_m"], path[-1], rtol=0, atol=1e-9)
        ),
        timeout_s=5.0,
    )
    np.testing.assert_allclose(snap["master"]["target"]["position_m"], path[-1], atol=1e-9)


def test_a_paused_loop_still_shows_config_changes(browsers, loop):
    a, _ = browsers
    loop.call(PatchConfig({"running": False}))
    t0 = time.perf_counter()
    loop.call(PatchConfig({"delay_ms": {"forward": 77}}))
    a.wait_for(value_update(a.gui_uuid(DELAY_LABEL), 77), since=t0)
    loop.call(PatchConfig({"running": True}))
