"""The console's page in a browser driven by Playwright: launching Chromium, finding the scene and the handle
gizmo on screen, dragging it, and timing what the page draws.

Used by the browser benchmark rows (:mod:`console.bench.page`) and the browser tests, so both open, drag
and time the page the same way. Playwright is imported by the caller; nothing here imports it.
"""

from __future__ import annotations

import shutil
import time

import numpy as np
import viser.transforms as vtf

from console.ui import layout

#: Chromium's flags: no sandbox (containers), software WebGL allowed, no background traffic.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = {"width": 1100, "height": 750}
#: Length of the gizmo's arrows (m), as :mod:`console.ui.handle` draws them; a grab is made near a tip.
GIZMO_ARROW_M = 0.07

#: Counts animation frames and long tasks (> 50 ms of main-thread work) from the call on.
_FRAME_STATS_JS = """(ms) => new Promise(resolve => {
  let frames = 0, longMs = 0;
  const obs = new PerformanceObserver(list => { for (const e of list.getEntries()) longMs += e.duration; });
  obs.observe({type: 'longtask'});
  const t0 = performance.now();
  const tick = () => {
    frames += 1;
    if (performance.now() - t0 < ms) { requestAnimationFrame(tick); return; }
    obs.disconnect();
    const s = (performance.now() - t0) / 1000;
    resolve({fps: frames / s, long_fraction: longMs / 1000 / s, seconds: s});
  };
  requestAnimationFrame(tick);
})"""


def dismiss_software_webgl_warning(page) -> None:
    """Hide viser's software-WebGL toast, which would cover the scene in every screenshot: a style rule,
    since a click on its close button waits for its slide-in to settle (seconds under software rendering)."""
    page.add_style_tag(content="#webgl-software-rendering { display: none !important; }")


def open_page(browser, port: int, query: str = "", *, timeout_ms: int = 120_000):
    """A new page (a context of its own) on the viewer at ``port`` (``query``: e.g. ``?fixedDpr=0.5``), once
    its panel is there (within ``timeout_ms``: slow on a busy machine); the software-WebGL toast dismissed."""
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(f"http://127.0.0.1:{port}/{query}")
    page.get_by_text("Controller", exact=True).wait_for(timeout=timeout_ms)
    dismiss_software_webgl_warning(page)
    return page


def chromium_path() -> str | None:
    """Debian's Chromium (``apt-get install -y chromium``), or None."""
    return shutil.which("chromium")


def scene_canvas_box(page) -> dict:
    """The three.js canvas: the largest one (uPlot charts draw on canvases too)."""
    rects = page.evaluate(
        "() => Array.from(document.querySelectorAll('canvas')).map(c => {"
        " const r = c.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })"
    )
    x, y, w, h = max(rects, key=lambda r: r[2] * r[3])
    return {"x": x, "y": y, "width": w, "height": h}


def to_pixels(camera, p_world, box) -> tuple[float, float]:
    """Project a world point with the browser's camera (OpenCV axes, vertical fov) to page pixels."""
    R = vtf.SO3(np.asarray(camera.wxyz)).as_matrix()
    x, y, z = R.T @ (np.asarray(p_world) - np.asarray(camera.position))
    f = 0.5 * box["height"] / np.tan(0.5 * camera.fov)
    return box["x"] + 0.5 * box["width"] + f * x / z, box["y"] + 0.5 * box["height"] + f * y / z


def gizmo_up_arrow_px(camera, gizmo_position_m, box) -> tuple[float, float]:
    """Page pixels of a point near the tip of the handle gizmo's vertical (blue) arrow, the gizmo at
    ``gizmo_position_m`` in the master base frame."""
    T = layout.T_WORLD_MASTER_BASE
    centre = T[:3, :3] @ np.asarray(gizmo_position_m, dtype=float) + T[:3, 3]
    return to_pixels(camera, centre + np.array([0.0, 0.0, 0.8 * GIZMO_ARROW_M]), box)


def pull(
    page, x: float, y: float, dy_px: float, steps: int, *, release: bool = True, dx_px: float = 0.0
) -> None:
    """Press at ``(x, y)`` and pull by ``dy_px`` down (and ``dx_px`` right) per step, a tenth of a second
    apart (held down after the last step unless ``release``)."""
    page.mouse.move(x, y)
    time.sleep(0.3)
    page.mouse.down()
    for i in range(1, steps + 1):
        page.mouse.move(x + dx_px * i, y + dy_px * i)
        time.sleep(0.1)
    if release:
        page.mouse.up()


def frame_stats(page, seconds: float) -> dict:
    """``{"fps", "long_fraction", "seconds"}``: animation frames per second the page drew over ``seconds``,
    and the fraction of that time its main thread spent in long tasks."""
    return page.evaluate(_FRAME_STATS_JS, 1e3 * float(seconds))
