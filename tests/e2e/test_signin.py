"""Roles and the control lease in real headless Chromium over the whole console (loop process, viewer behind
its sign-in gate, REST API): a page that has not signed in gets only the form; an observer's drag moves
nothing and its driving controls are disabled with the reason; the operator takes control and drives; the
instructor takes over and the operator's gizmo and driving controls go; the instructor gives control back to
the operator's browser; closing the operator's page (the holder) ends the lease and the slave holds."""

from __future__ import annotations

import time

import numpy as np
import pytest

from console.app import Console
from console.auth.users import Users, save
from console.config import Settings
from console.ui.page import (
    CHROMIUM_ARGS,
    VIEWPORT,
    dismiss_software_webgl_warning,
    gizmo_up_arrow_px,
    pull,
    scene_canvas_box,
)
from tests.e2e.conftest import ARTIFACTS, PAGE_QUERY, chromium

pytestmark = pytest.mark.browser

PASSPHRASE = "correct horse battery"
assert CHROMIUM_ARGS and VIEWPORT  # the pages below are opened as console.ui.page opens them


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    users = Users()
    for name, role in (("olga", "observer"), ("otto", "operator"), ("ina", "instructor")):
        users, _token = users.add(name, role, PASSPHRASE)
    path = tmp_path_factory.mktemp("users") / "users.toml"
    save(users, path)
    settings = Settings(viewer_port=0, api_port=0, record=False, users_file=str(path))
    c = Console(settings, token="the-instructors-token").start()
    yield c
    c.stop()


def _sign_in(browser, console: Console, user: str):
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(console.viewer_url + "/" + PAGE_QUERY)
    page.fill("#user", user)
    page.fill("#passphrase", PASSPHRASE)
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("Controller", exact=True).wait_for(timeout=120_000)
    assert page.url.endswith(PAGE_QUERY)  # back on the page it came from, with its render option
    dismiss_software_webgl_warning(page)
    page.get_by_text(f"Signed in as {user}", exact=False).wait_for(timeout=30_000)
    return page


def _client_of(console: Console, user: str):
    for client_id, actor in console.ui.signer.actors.items():
        if actor.user == user:
            return console.viewer.get_clients()[client_id]
    raise AssertionError(f"{user} has no browser")


def _drag_up(console: Console, page, user: str) -> None:
    camera = _client_of(console, user).camera
    x, y = gizmo_up_arrow_px(camera, console.ui.gizmo.controls.position, scene_canvas_box(page))
    pull(page, x, y, -4, 8)


def _slave(console: Console) -> np.ndarray:
    return np.array(console.loop.snapshot()["slave"]["actuators"])


def test_roles_and_the_lease_in_real_browsers(console):
    with chromium() as browser:
        stranger = browser.new_page(viewport=VIEWPORT)
        stranger.goto(console.viewer_url + "/")
        stranger.get_by_role("button", name="Sign in").wait_for(timeout=30_000)
        assert console.viewer.get_clients() == {}  # the form only: no websocket, no scene
        stranger.close()

        observer = _sign_in(browser, console, "olga")
        operator = _sign_in(browser, console, "otto")
        for page in (observer, operator):  # nobody holds control: neither page's driving controls work
            assert page.get_by_role("button", name="Enable", exact=True).is_disabled()
            assert page.get_by_role("button", name="Clutch: free the master").is_disabled()
        observer.get_by_text("Observers watch: driving needs the operator role", exact=False).wait_for()
        time.sleep(2.0)
        before = _slave(console)
        _drag_up(console, observer, "olga")  # the observer's page has no gizmo: the drag turns the view
        time.sleep(2.0)
        assert np.array_equal(_slave(console), before), "an observer's drag moved the slave"
        assert console.loop.snapshot()["lease"] is None

        operator.get_by_role("button", name="Take control").click()
        deadline = time.monotonic() + 20
        while (console.loop.snapshot()["lease"] or {}).get("user") != "otto":
            assert time.monotonic() < deadline, "the operator never got the lease"
            time.sleep(0.2)
        operator.get_by_text("Release control", exact=True).wait_for(timeout=20_000)
        enable = operator.get_by_role("button", name="Enable", exact=True)
        deadline = time.monotonic() + 20
        while enable.is_disabled():  # the holder's driving controls come on with its lease
            assert time.monotonic() < deadline, "the holder's Enable stayed disabled"
            time.sleep(0.2)
        assert observer.get_by_role("button", name="Enable", exact=True).is_disabled()
        # The camera's pedal and joints in each Control box: the holder's on, the observer's off.
        boxes = console.ui.lease_panel.boxes
        otto_box, olga_box = (boxes[_client_of(console, u).client_id] for u in ("otto", "olga"))
        deadline = time.monotonic() + 20
        while otto_box.camera.pedal.disabled or not olga_box.camera.pedal.disabled:
            assert time.monotonic() < deadline, "the Control boxes' camera drives did not follow the lease"
            time.sleep(0.2)
        assert all(s.disabled for s in olga_box.camera.sliders.values())
        time.sleep(1.5)  # the operator's page draws the gizmo now
        before = _slave(console)
        if console.loop.snapshot()["mode"] == "holding":  # a loop starved past its watchdog by a busy host
            operator.get_by_role("button", name="Enable", exact=True).click()  # as the holder would
            deadline = time.monotonic() + 20
            while console.loop.snapshot()["mode"] == "holding":
                assert time.monotonic() < deadline, "the holder's Enable did not resume the robot"
                time.sleep(0.2)
        home_z = console.loop.snapshot()["master"]["target"]["position_m"][2]
        for _attempt in range(3):  # a software-rendered page may draw the gizmo a few frames late: again
            _drag_up(console, operator, "otto")
            time.sleep(1.0)
            if console.loop.snapshot()["master"]["target"]["position_m"][2] > home_z + 0.002:
                break
        moved = console.loop.snapshot()["master"]["target"]["position_m"][2] - home_z
        assert moved > 0.002, f"the operator's drags did not move the master's target ({moved:.4f} m)"
        deadline = time.monotonic() + 20
        while np.abs(_slave(console) - before).max() < 1e-4:
            last = [e["message"] for e in console.loop.call(_read_events())["events"][-4:]]
            snap = console.loop.snapshot()
            assert time.monotonic() < deadline, f"the drag did not move the slave: {snap['mode']} {last}"
            time.sleep(0.2)

        instructor = _sign_in(browser, console, "ina")
        instructor.get_by_role("button", name="Take over from otto").click()
        operator.get_by_text("Control taken over", exact=False).wait_for(timeout=20_000)
        operator.get_by_role("button", name="Take control (held)").wait_for(timeout=20_000)
        assert operator.get_by_role("button", name="Take control (held)").is_disabled()
        operator.get_by_text("ina has control", exact=False).wait_for(timeout=20_000)
        assert operator.get_by_role("button", name="Enable", exact=True).is_disabled()
        assert operator.get_by_role("button", name="Reset", exact=True).is_disabled()
        assert console.loop.snapshot()["lease"]["user"] == "ina"
        ARTIFACTS.mkdir(exist_ok=True)
        operator.screenshot(path=str(ARTIFACTS / "console_lease_taken_over.png"))

        # The instructor gives control to the operator's browser (the one other that may drive), which
        # then closes its page.
        give = instructor.get_by_role("button", name="Give control", exact=True)
        deadline = time.monotonic() + 20
        while give.is_disabled():
            assert time.monotonic() < deadline, "the instructor's Give control stayed disabled"
            time.sleep(0.2)
        give.click()
        deadline = time.monotonic() + 20
        while (console.loop.snapshot()["lease"] or {}).get("user") != "otto":
            assert time.monotonic() < deadline, "the instructor's grant never reached the operator"
            time.sleep(0.2)
        assert console.loop.snapshot()["lease"]["via"] == f"browser #{_client_of(console, 'otto').client_id}"
        operator.get_by_text("You have control", exact=False).wait_for(timeout=20_000)
        operator.close()  # the holder's page closes: the lease ends, the slave holds
        deadline = time.monotonic() + 20
        while console.loop.snapshot()["lease"] is not None or console.loop.snapshot()["mode"] != "holding":
            assert time.monotonic() < deadline, "closing the holder's page did not end the lease and hold"
            time.sleep(0.2)
        held = _slave(console)
        time.sleep(1.0)
        assert np.abs(_slave(console) - held).max() < 1e-6  # no drift
        events = console.loop.call(_read_events())["events"]
        kinds = [(e["kind"], e["values"].get("user")) for e in events]
        assert ("lease", "otto") in kinds and ("lease", "ina") in kinds
        assert any(
            k == "audit" and "signed in" in e["message"] for e, (k, _u) in zip(events, kinds, strict=True)
        )


def _read_events():
    from console.auth.roles import Actor
    from console.sim.commands import ReadEvents, Signed

    return Signed(Actor("test", "observer"), ReadEvents(-1))
