"""Benchmark rows for the operator's view: how exactly its picture is one video delay late, and the loop's
rate while a lab view and an operator's view stream to two real browsers.

Both sessions run the simulated loop in its own process and the console publishing to a viser server, the
operator's target circling so that every body moves, under a backward delay of :data:`BACKWARD_MS` and a
video latency of :data:`VIDEO_LATENCY_MS`. The age error is read per published frame drawn for an
operator's browser (``OperatorViews.age_error_s``): the loop's time when the frame was drawn (its newest
snapshot's, plus how long ago that snapshot arrived) minus the time of the snapshot shown, minus the
intended delay. The camera arm runs in :data:`CAMERA_MODE`.
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Iterator

import numpy as np

from console.bench import row
from console.bench.hand import CirclingHand
from console.bench.readings import loop_readings
from console.config import SCENE_RATE_HZ

#: The delays the operator's picture is late by (ms): the backward channel's and the video's own.
BACKWARD_MS = 100
VIDEO_LATENCY_MS = 50
#: The camera arm's mode during the rows: following the tool tip, as a scope holder in use would.
CAMERA_MODE = "follow"
#: Seconds of streaming before anything is read, and how many one-second loop readings are taken.
WARMUP_S = 2.0
READINGS = 5
#: One published frame (ms): the age error's target.
FRAME_MS = 1e3 / SCENE_RATE_HZ


@contextlib.contextmanager
def _console() -> Iterator[tuple]:
    """The loop, a console on a viser server, and the operator's hand circling; all stopped after."""
    import viser

    from console.sim.client import LoopClient
    from console.sim.commands import PatchConfig, SetCamera
    from console.ui import ConsoleUI

    loop = LoopClient().start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop).start()
    loop.call(PatchConfig({"delay_ms": {"forward": BACKWARD_MS, "backward": BACKWARD_MS}}))
    loop.call(SetCamera({"mode": CAMERA_MODE, "video_latency_ms": VIDEO_LATENCY_MS}))
    hand = CirclingHand(loop).start()
    try:
        yield loop, server, ui
    finally:
        hand.stop()
        ui.stop()
        server.stop()
        loop.stop()


def _age_errors_ms(ui, since: int) -> np.ndarray:
    """The age errors (ms) of the operator's frames drawn since frame number ``since``."""
    ops = ui.operator
    n = min(ops.frames - since, len(ops.age_error_s))
    if n <= 0:
        raise RuntimeError("no frame was drawn for the operator's view")
    index = np.arange(ops.frames - n, ops.frames) % len(ops.age_error_s)
    return 1e3 * ops.age_error_s[index]


@functools.lru_cache(maxsize=1)
def _probe_session() -> dict[str, float]:
    """One operator's view in a websocket client standing in for a browser."""
    from console.ui.probe import ViewerProbe

    with _console() as (loop, server, ui):
        before = set(server.get_clients())
        probe = ViewerProbe(server.get_port()).start()
        try:
            deadline = time.monotonic() + 10.0
            while not set(server.get_clients()) - before:
                if time.monotonic() > deadline:
                    raise RuntimeError("the server never counted the probe as a browser")
                time.sleep(0.02)
            client = server.get_clients()[min(set(server.get_clients()) - before)]
            ui.operator.choose(client, True)
            time.sleep(WARMUP_S)
            since = ui.operator.frames
            rate, p99 = loop_readings(loop, READINGS)
            errors = _age_errors_ms(ui, since)
        finally:
            probe.stop()
    return {"age_p99_ms": float(np.percentile(errors, 99)), "age_min_ms": float(errors.min()),
            "age_median_ms": float(np.median(errors)), "frames": float(len(errors)), "rate_hz": rate,
            "p99_ms": p99}  # fmt: skip


@functools.lru_cache(maxsize=1)
def _browser_session() -> dict[str, float]:
    """Two headless Chromium pages on the console: one in the lab view, one in the operator's."""
    from console.ui.page import CHROMIUM_ARGS, chromium_path, frame_stats, open_page

    path = chromium_path()
    if path is None:
        raise RuntimeError("Debian's chromium is not installed (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    with _console() as (loop, server, ui), sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        try:
            lab = open_page(browser, server.get_port())
            operator = open_page(browser, server.get_port())
            operator.get_by_text("Operator's", exact=True).click()
            deadline = time.monotonic() + 30.0
            while not ui.operator.views:
                if time.monotonic() > deadline:
                    raise RuntimeError("the operator's page never chose the operator's view")
                time.sleep(0.1)
            time.sleep(WARMUP_S)
            since = ui.operator.frames
            rate, p99 = loop_readings(loop, READINGS)
            errors = _age_errors_ms(ui, since)
            lab_fps = float(frame_stats(lab, 2.0)["fps"])
            operator_fps = float(frame_stats(operator, 2.0)["fps"])
        finally:
            browser.close()
    return {"rate_hz": rate, "p99_ms": p99, "age_p99_ms": float(np.percentile(errors, 99)),
            "lab_fps": lab_fps, "operator_fps": operator_fps}  # fmt: skip


@row("operator: delayed-view age error (measured minus intended), p99", unit="ms", op="<=",
     target=FRAME_MS, group="operator")  # fmt: skip
def age_error_p99() -> float:
    return _probe_session()["age_p99_ms"]


@row("operator: loop rate, one lab and one operator's view in Chromium (worst second)", unit="Hz", op=">=",
     target=999.0, group="operator")  # fmt: skip
def loop_rate_two_browsers() -> float:
    return _browser_session()["rate_hz"]


@row("operator: loop step period p99, one lab and one operator's view in Chromium", unit="ms", op="<=",
     target=1.2, group="operator")  # fmt: skip
def loop_p99_two_browsers() -> float:
    return _browser_session()["p99_ms"]


@row("operator: delayed-view age error, p99, one lab and one operator's view in Chromium", unit="ms",
     op="<=", target=FRAME_MS, group="operator")  # fmt: skip
def age_error_p99_two_browsers() -> float:
    return _browser_session()["age_p99_ms"]
