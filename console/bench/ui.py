"""Benchmark rows for the browser console: the loop's timing while a viewer streams, and command latency.

One session serves every row: the simulated loop in its own process, the console publishing to a viser
server, and a websocket client standing in for the browser (it receives and decodes the whole stream, as
a browser's network layer does, without a browser's rendering cost on this machine). The operator's
target circles while the loop's timing is read, so the scene streams continuously.

Latency is measured from sending a command to the loop (a new operator target) to the moment the websocket
client receives the scene message that shows it (the handle gizmo moving to the new target): loop queue,
loop tick, snapshot, publisher frame, websocket.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from console.bench import row
from console.bench.hand import CirclingHand
from console.bench.readings import loop_readings

#: Seconds of streaming before the loop's timing is read, and how many one-second readings are taken.
WARMUP_S = 2.0
READINGS = 4
#: Commands timed for the latency rows.
LATENCY_TRIALS = 40
GIZMO = "/master_base/operator_target"


@functools.lru_cache(maxsize=1)
def _session() -> dict[str, float]:
    import viser

    from console.sim.client import LoopClient
    from console.sim.commands import SetMasterTarget
    from console.ui import ConsoleUI
    from console.ui.probe import ViewerProbe

    loop = LoopClient().start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop).start()
    probe = ViewerProbe(server.get_port()).start()
    home = np.asarray(loop.snapshot()["master"]["target"]["position_m"], dtype=float)
    hand = CirclingHand(loop)
    try:
        hand.start()
        time.sleep(WARMUP_S)
        rate_hz, p99_ms = loop_readings(loop, READINGS)
        streamed = len(probe.find(lambda m: m["type"] in ("SetPositionMessage", "SetOrientationMessage")))
        hand.stop()
        latencies = []
        for i in range(LATENCY_TRIALS):
            time.sleep(0.05)
            p = home + np.array([0.0, 0.0, 0.001 * (i + 1)])
            t0 = time.perf_counter()
            loop.send(SetMasterTarget(tuple(p)))

            def shows(m: dict, p=p) -> bool:
                return (
                    m["type"] == "SetPositionMessage"
                    and m["name"] == GIZMO
                    and np.allclose(m["position"], p, atol=1e-7)
                )

            t1, _ = probe.wait_for(shows, timeout_s=2.0, since=t0)
            latencies.append(t1 - t0)
        if streamed == 0:
            raise RuntimeError("the viewer received no scene updates while the loop's timing was read")
        return {
            "rate_hz": rate_hz,
            "p99_ms": p99_ms,
            "latency_median_ms": 1e3 * float(np.median(latencies)),
            "latency_p95_ms": 1e3 * float(np.percentile(latencies, 95)),
            "frame_ms": 1e3 * float(np.median(ui.frame_s[: min(ui.frames, len(ui.frame_s))])),
        }
    finally:
        hand.stop()
        probe.stop()
        ui.stop()
        server.stop()
        loop.stop()


@row("ui: loop rate with a viewer streaming (worst second)", unit="Hz", op=">=", target=999.0, group="ui")
def loop_rate_streaming() -> float:
    return _session()["rate_hz"]


@row("ui: loop step period p99 with a viewer streaming", unit="ms", op="<=", target=1.2, group="ui")
def loop_p99_streaming() -> float:
    return _session()["p99_ms"]


@row("ui: command to scene stream latency, median", unit="ms", op="<=", target=50.0, group="ui")
def command_latency_median() -> float:
    return _session()["latency_median_ms"]


@row("ui: command to scene stream latency, p95", unit="ms", op="<=", target=50.0, group="ui")
def command_latency_p95() -> float:
    return _session()["latency_p95_ms"]


@row("ui: publisher frame (scene, widgets, plots), median", unit="ms", op="<=", target=10.0, group="ui")
def publisher_frame() -> float:
    return _session()["frame_ms"]
