"""Benchmark rows of the loop's rate with the newer per-tick work on: a supervisory plan running while the
predictive display's phantom streams to a viewer, and a palpation scene of four inclusions pressed with
the tactile array sampled at 1 kHz.

Each session is the simulated loop in its own process (as ``serve`` runs it); the plan session adds the
console publishing to a viser server and a websocket client standing in for the browser.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from console.bench import row
from console.bench.readings import loop_readings

#: Seconds before the loop's timing is read, and how many one-second readings are taken.
WARMUP_S = 1.5
READINGS = 4
#: Three tool-tip points above the default bump (fulcrum frame, m), visited in turn with a press on one.
WAYPOINTS = (
    {"position_m": [0.008, 0.0, 0.104], "speed_m_s": 0.02, "tolerance_m": 1e-3},
    {"position_m": [0.0, 0.0, 0.111], "speed_m_s": 0.01, "tolerance_m": 1e-3, "press_n": 1.0, "hold_s": 0.5},
    {"position_m": [0.0, 0.006, 0.1], "speed_m_s": 0.02, "tolerance_m": 1e-3},
)
#: Four buried inclusions (the patch's frame: x, y across it, z depth below its top, m).
INCLUSIONS = tuple(
    {"center_m": [x, y, 0.006], "radii_m": [0.003, 0.003, 0.003], "stiffness_ratio": 4.0}
    for x in (-0.008, 0.008)
    for y in (-0.008, 0.008)
)


@functools.lru_cache(maxsize=1)
def _plan_session() -> dict[str, float]:
    import viser

    from console.sim import commands as cmd
    from console.sim.client import LoopClient
    from console.ui import ConsoleUI
    from console.ui.probe import ViewerProbe

    loop = LoopClient().start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, loop).start()
    probe = ViewerProbe(server.get_port()).start()
    try:
        time.sleep(WARMUP_S)  # the viewer connected and drawn before the plan
        loop.call(cmd.PatchConfig({"mode": "supervisory", "predictive_display": True}))
        loop.call(cmd.Enable())
        loop.call(cmd.SubmitPlan([dict(w) for w in WAYPOINTS]))
        time.sleep(WARMUP_S)
        rate_hz, p99_ms = loop_readings(loop, READINGS)
        plan = loop.snapshot()["plan"]
        if plan is None or plan["state"] not in ("sent", "running", "done"):
            raise RuntimeError(f"the plan did not run while the loop's timing was read: {plan}")
        if not probe.find(lambda m: m["type"] in ("SetPositionMessage", "SetOrientationMessage")):
            raise RuntimeError("the viewer received no scene updates while the loop's timing was read")
        return {"rate_hz": rate_hz, "p99_ms": p99_ms}
    finally:
        probe.stop()
        ui.stop()
        server.stop()
        loop.stop()


@functools.lru_cache(maxsize=1)
def _palpation_session() -> dict[str, float]:
    from console.sim import commands as cmd
    from console.sim.client import LoopClient

    loop = LoopClient().start()
    try:
        loop.call(cmd.SetTissueScene({"scene": "custom", "inclusions": [dict(i) for i in INCLUSIONS],
                                      "tactile": {"rate_hz": 1000.0}}))  # fmt: skip
        home = np.asarray(loop.snapshot()["master"]["target"]["position_m"], dtype=float)
        loop.call(cmd.SetMasterTarget(tuple(home + np.array([0.0, 0.0, -0.05]))))  # pressing on the patch
        time.sleep(WARMUP_S)
        rate_hz, p99_ms = loop_readings(loop, READINGS)
        tactile = loop.snapshot().get("tactile")
        if not tactile or float(np.max(tactile["pressure_kpa"])) <= 0.0:
            raise RuntimeError("the tool did not press on the palpation patch while the timing was read")
        return {"rate_hz": rate_hz, "p99_ms": p99_ms}
    finally:
        loop.stop()


@row("plans: loop rate, a plan running and the phantom streaming (worst second)", unit="Hz", op=">=",
     target=999.0, group="plans")  # fmt: skip
def loop_rate_plan() -> float:
    return _plan_session()["rate_hz"]


@row("plans: loop step period p99, a plan running and the phantom streaming", unit="ms", op="<=",
     target=1.2, group="plans")  # fmt: skip
def loop_p99_plan() -> float:
    return _plan_session()["p99_ms"]


@row("palpation: loop rate, 4 inclusions pressed, taxels at 1 kHz (worst second)", unit="Hz", op=">=",
     target=999.0, group="palpation")  # fmt: skip
def loop_rate_palpation() -> float:
    return _palpation_session()["rate_hz"]


@row("plans: delay-study, the full table (28 runs, two workers), wall time", unit="s", op="<=", target=120.0,
     group="plans")  # fmt: skip
def delay_study_wall() -> float:
    """``python -m console delay-study``'s table: four modes x seven delays of ``press-points`` in two
    worker processes, from the first submission to the last row (each worker's first compile included)."""
    from console.sim.delay_study import run_study

    return float(run_study(workers=2).seconds)
