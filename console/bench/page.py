"""Benchmark rows for the console's page in a real browser: frame rate and main-thread load with the loop
streaming and paused, and the time from a drag of the handle gizmo to the loop taking it.

One session: the simulated loop in its own process, the console publishing to a viser server, Debian's
Chromium (headless, software WebGL: what a laptop without a GPU gets) on the console's page through
Playwright. The operator's target circles while the streaming rows are read, so every body moves every
frame. A drag is a mouse press on the gizmo's vertical arrow and moves of a few pixels; its latency is from
the mouse event to the loop's snapshot showing the new target (viser's websocket, the gizmo callback, the
loop's command queue and tick). ``CONSOLE_BENCH_PAGE_QUERY`` (e.g. ``?fixedDpr=0.5``) is added to the page's
address, to time viser's render options.
"""

from __future__ import annotations

import functools
import os
import time

import numpy as np

from console.bench import row
from console.bench.hand import CirclingHand

#: Seconds each frame-rate reading lasts, and drags timed.
READ_S = 5.0
DRAGS = 20


def _drags(page, ui, loop) -> list[float]:
    """Seconds from each mouse move of a held drag to the loop's snapshot showing a new master target."""
    from console.ui.page import gizmo_up_arrow_px, scene_canvas_box

    camera = next(iter(ui.server.get_clients().values())).camera
    x, y = gizmo_up_arrow_px(camera, ui.gizmo.controls.position, scene_canvas_box(page))
    page.mouse.move(x, y)
    time.sleep(0.3)
    page.mouse.down()
    out = []
    try:
        for i in range(1, DRAGS + 1):
            before = np.asarray(loop.snapshot()["master"]["target"]["position_m"])
            t0 = time.perf_counter()
            page.mouse.move(x, y - 2.0 * i)
            loop.wait_snapshot(
                lambda s, b=before: not np.allclose(s["master"]["target"]["position_m"], b, atol=1e-9),
                timeout_s=10.0,
            )
            out.append(time.perf_counter() - t0)
            time.sleep(0.1)
    finally:
        page.mouse.up()
    return out


@functools.lru_cache(maxsize=1)
def _session() -> dict[str, float]:
    import viser

    from console.sim.client import LoopClient
    from console.sim.commands import PatchConfig, Reset
    from console.ui import ConsoleUI
    from console.ui.page import CHROMIUM_ARGS, chromium_path, frame_stats, open_page

    path = chromium_path()
    if path is None:
        raise RuntimeError("Debian's chromium is not installed (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    loop = LoopClient().start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop).start()
    hand = CirclingHand(loop)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
            try:
                page = open_page(browser, server.get_port(), os.environ.get("CONSOLE_BENCH_PAGE_QUERY", ""))
                time.sleep(2.0)  # the first frames and meshes
                hand.start()
                time.sleep(1.0)
                streaming = frame_stats(page, READ_S)
                hand.stop()
                loop.call(PatchConfig({"running": False}))
                time.sleep(1.0)
                paused = frame_stats(page, READ_S)
                loop.call(PatchConfig({"running": True}))
                loop.call(Reset())
                time.sleep(1.5)  # the gizmo back at home in the page
                drags = _drags(page, ui, loop)
            finally:
                browser.close()
        return {
            "fps_streaming": float(streaming["fps"]),
            "fps_paused": float(paused["fps"]),
            "long_streaming": float(streaming["long_fraction"]),
            "long_paused": float(paused["long_fraction"]),
            "drag_median_ms": 1e3 * float(np.median(drags)),
            "drag_p95_ms": 1e3 * float(np.percentile(drags, 95)),
        }
    finally:
        hand.stop()
        ui.stop()
        server.stop()
        loop.stop()


@row("page: frames/s, loop streaming (headless Chromium)", unit="fps", op=">=", target=10.0, group="page")
def fps_streaming() -> float:
    return _session()["fps_streaming"]


@row("page: frames/s, loop paused", unit="fps", op=">=", target=10.0, group="page")
def fps_paused() -> float:
    return _session()["fps_paused"]


@row("page: main thread in long tasks, streaming", unit="fraction", op="<=", target=0.5, group="page")
def long_streaming() -> float:
    return _session()["long_streaming"]


@row("page: main thread in long tasks, paused", unit="fraction", op="<=", target=0.5, group="page")
def long_paused() -> float:
    return _session()["long_paused"]


@row("page: drag to loop, median", unit="ms", op="<=", target=100.0, group="page")
def drag_median() -> float:
    return _session()["drag_median_ms"]


@row("page: drag to loop, p95", unit="ms", op="<=", target=250.0, group="page")
def drag_p95() -> float:
    return _session()["drag_p95_ms"]
