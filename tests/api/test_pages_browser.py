"""The landing page and the API reference in Debian's headless Chromium: what a person sees works."""

from __future__ import annotations

import shutil

import pytest
from api_fake_world import TOKEN

from console.api import ApiServer

pytestmark = pytest.mark.browser

CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update"]


@pytest.fixture
def page(app):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with ApiServer(app, port=0) as server, sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 800})
        page.base_url = server.url
        yield page
        browser.close()


def test_landing_page_shows_live_state_once_given_the_token(page):
    page.goto(page.base_url + "/")
    page.locator("#health-text").filter(has_text="loop running").wait_for(timeout=10_000)
    assert page.locator("#m-mode").inner_text() == "\u2014"  # nothing without the token
    page.fill("#token", "wrong")
    page.click("#connect")
    page.locator("#live-hint").filter(has_text="refused").wait_for(timeout=10_000)
    page.fill("#token", TOKEN)
    page.click("#connect")
    page.locator("#m-mode").filter(has_text="following").wait_for(timeout=10_000)
    assert page.locator("#m-controller").inner_text() == "kff_rsc"
    assert page.locator("#m-rate").inner_text() == "1000.0 Hz"
    assert page.get_attribute("a.card.primary", "href") == "http://127.0.0.1:8080"


def test_api_reference_renders_the_schema_and_tries_a_request(page):
    page.goto(page.base_url + "/docs#get-api-state")
    op = page.locator("details#get-api-state")
    op.wait_for(timeout=10_000)
    assert op.get_attribute("open") is not None  # the deep link opened it
    assert page.locator("details#patch-api-config").count() == 1
    page.fill("#token", TOKEN)
    page.click("#save")
    op.locator("button.send").click()
    out = op.locator("pre.out")
    out.filter(has_text="200 OK").wait_for(timeout=10_000)
    assert '"mode": "following"' in out.inner_text()
