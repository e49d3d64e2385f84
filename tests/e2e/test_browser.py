"""The console in a real headless Chromium: it renders, its controls reach the loop, the gizmo drives it."""

import io
import time

import numpy as np
import pytest

from console.sim.commands import PatchConfig, Reset, SetMasterTarget
from console.ui.page import dismiss_software_webgl_warning, gizmo_up_arrow_px, pull, scene_canvas_box
from tests.e2e.conftest import ARTIFACTS
from tests.ui.fakes import MASTER_HOME_M

pytestmark = pytest.mark.browser


def screenshot_array(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"), dtype=float)


def test_page_renders_a_scene(page, console, loop):
    # Press the tool into the tissue so the picture shows contact, both force arrows and the shell.
    loop.call(SetMasterTarget(tuple(MASTER_HOME_M - np.array([0.0, 0.0, 0.15]))))
    time.sleep(3.0)
    box = scene_canvas_box(page)
    assert box["width"] > 400 and box["height"] > 300
    img = screenshot_array(page)
    scene = img[int(box["y"]) : int(box["y"] + box["height"]), : int(0.6 * box["width"])]
    assert scene.std() > 10, "the 3D view is blank"
    dismiss_software_webgl_warning(page)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "console.png"))
    for tab, name in (("Plots", "console_plots.png"), ("Safety", "console_safety.png")):
        page.get_by_text(tab, exact=True).click()
        time.sleep(2.0)  # a few plot updates
        page.screenshot(path=str(ARTIFACTS / name))
    page.get_by_text("Teleoperation", exact=True).click()


def test_controller_dropdown_and_delay_slider_are_there(page):
    assert page.get_by_text("Controller", exact=True).is_visible()
    label = page.get_by_text("Delay master→slave (ms)")
    assert label.count() == 1
    assert label.locator("xpath=ancestor::div[.//*[@role='slider']][1]").locator("[role=slider]").count() == 1


def test_moving_the_delay_slider_changes_the_loops_delay(page, loop):
    loop.call(PatchConfig({"delay_ms": {"forward": 0}, "delay_linked": True}))
    row = page.get_by_text("Delay master→slave (ms)").locator("xpath=ancestor::div[.//*[@role='slider']][1]")
    track = row.locator(".mantine-Slider-root").first
    track.scroll_into_view_if_needed()
    bb = track.bounding_box()
    page.mouse.click(bb["x"] + 0.25 * bb["width"], bb["y"] + 0.5 * bb["height"])
    snap = loop.wait_snapshot(lambda s: s["config"]["delay_ms"]["forward"] > 0, timeout_s=5.0)
    assert 300 < snap["config"]["delay_ms"]["forward"] < 700  # a quarter of 0-2000 ms
    assert snap["config"]["delay_ms"]["backward"] == snap["config"]["delay_ms"]["forward"]


def test_dragging_the_gizmo_moves_the_slave(page, console, loop):
    loop.call(Reset())
    loop.call(PatchConfig({"delay_ms": {"forward": 0}}))
    loop.wait_snapshot(lambda s: s["time_s"] > 0.3)
    time.sleep(1.0)  # the gizmo settles at the home target in the browser
    page.mouse.move(5, 5)
    camera = next(iter(console.server.get_clients().values())).camera
    start = np.asarray(loop.snapshot()["slave"]["pose"]["position_m"])
    # Grab the gizmo's vertical (blue) arrow near its tip and pull it up.
    x, y = gizmo_up_arrow_px(camera, console.gizmo.controls.position, scene_canvas_box(page))
    pull(page, x, y, -3, 15)
    snap = loop.wait_snapshot(
        lambda s: np.linalg.norm(np.asarray(s["slave"]["pose"]["position_m"]) - start) > 0.005, timeout_s=5.0
    )
    assert snap["master"]["target"]["position_m"][2] > MASTER_HOME_M[2] + 0.01  # the hand went up
    assert snap["slave"]["pose"]["position_m"][2] < start[2]  # so did the tool (-z in the fulcrum frame)


def _luminance(rgb: str) -> float:
    """WCAG relative luminance of a CSS ``rgb(r, g, b)`` colour."""
    r, g, b = (int(v) / 255 for v in rgb[rgb.index("(") + 1 : rgb.index(")")].split(",")[:3])

    def lin(c: float) -> float:
        return c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4

    return 0.2126 * lin(r) + 0.7152 * lin(g) + 0.0722 * lin(b)


def test_the_panels_labels_are_readable(page):
    """Labels at WCAG AA contrast (4.5:1) against the panel, not in the grey that reads as disabled."""
    colours = page.evaluate(
        """() => ['Controller', 'Run'].map(t => {
            const el = Array.from(document.querySelectorAll('label')).find(e => e.textContent.trim() === t);
            let bg = el, c = 'rgba(0, 0, 0, 0)';
            while (bg && (c === 'rgba(0, 0, 0, 0)' || c === 'transparent')) {
                c = getComputedStyle(bg).backgroundColor; bg = bg.parentElement;
            }
            return [getComputedStyle(el).color, c];
        })"""
    )
    for fg, bg in colours:
        hi, lo = sorted((_luminance(fg), _luminance(bg)), reverse=True)
        assert (hi + 0.05) / (lo + 0.05) >= 4.5, (fg, bg)


def test_hovering_the_motion_chart_reads_its_values_out(page, loop):
    """The charts' legends give the values under the cursor, and the readout the latest ones."""
    loop.call(SetMasterTarget(tuple(MASTER_HOME_M + np.array([0.0, 0.0, 0.01]))))
    page.get_by_text("Plots", exact=True).click()
    chart = page.locator(".uplot:visible").first  # the motion chart, the tab's first
    chart.locator(".u-over").wait_for(timeout=30_000)
    time.sleep(1.5)  # a few plot updates
    box = chart.locator(".u-over").bounding_box()
    page.mouse.move(box["x"] + 0.8 * box["width"], box["y"] + 0.5 * box["height"])
    time.sleep(0.5)
    values = chart.locator(".u-legend .u-value").all_inner_texts()
    assert len(values) == 4 and all(v.strip() not in ("", "--") for v in values), values
    assert page.get_by_text("now: master x scale", exact=False).first.is_visible()
    scales = page.evaluate(
        """() => Object.values(window.__viserTestpoints?.uplots || {}).map(u => ({
            title: u.chart.root.querySelector('.u-title')?.textContent || '', min: u.chart.scales.y?.min}))"""
    )
    force = [s for s in scales if s["title"].startswith("Force")]
    assert force and force[0]["min"] == 0, scales  # forces from 0
    page.get_by_text("Teleoperation", exact=True).click()
