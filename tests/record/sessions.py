"""Helpers for the recording tests: short sessions of the real simulated world, recorded like ``serve`` does.

A session is driven headless (the operator presses into the tissue and moves sideways, so forces, the force
bound and events all appear), its drained chunks fed to a :class:`~console.record.Recorder` exactly as the
loop client would, and the rows the world produced are kept to compare with what reads back.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from console.record import Recorder
from console.sim.commands import Clutch, PatchConfig
from console.sim.liveconfig import apply_patch, default_config
from console.sim.world import World, WorldParams

#: Ticks of the shared session (the world is slow on a loaded 2-core machine: keep it short).
SESSION_TICKS = 500


@dataclass
class Session:
    path: Path
    rows: np.ndarray  # every row the world produced, in order
    events: list[dict]
    changes: list[dict]
    controller: str
    delay_ms: int


def operator_target(home: np.ndarray, k: int) -> np.ndarray:
    """Press 6 cm down (onto the tissue) within 0.3 s, with a sideways wave."""
    t = k * 1e-3
    return home + np.array([0.01 * np.sin(4 * t), 0.004 * np.cos(3 * t), -0.06 * min(t / 0.3, 1.0)])


def fake_link_snapshot() -> dict:
    """What the recorder reads of the live snapshot besides the rows: link health and loop timing."""
    loop = {"rate_hz": 1000.0, "step_p99_ms": 1.05, "compute_p99_ms": 0.3, "overruns": 0, "ticks": 1}
    return {"time_s": 0.0, "link": {"status": "ok", "kind": "sim"}, "loop": loop}


def record_world(
    path: Path,
    ticks: int = SESSION_TICKS,
    *,
    controller: str = "pd",
    delay_ms: int = 20,
    patches: dict[int, dict] | None = None,
    clutch: dict[int, bool] | None = None,
    recorder_kwargs: dict | None = None,
) -> Session:
    config = apply_patch(default_config(), {"controller": controller, "delay_ms": {"forward": delay_ms}})
    world = World(WorldParams(seed=0), config)
    kwargs = {"snapshot": fake_link_snapshot, "flush_rows": 100, **(recorder_kwargs or {})}
    recorder = Recorder(path=path, config=world.config.to_json(), **kwargs).start()
    home = world.master.position_m.copy()
    rows, events, changes = [], [], []
    patches = patches or {}
    clutch = clutch or {}
    for k in range(ticks):
        if k in patches:
            world.handle(PatchConfig(patches[k]))
        if k in clutch:
            world.handle(Clutch(engaged=clutch[k]))
        world.set_target(operator_target(home, k))
        world.step()
        if k % 10 == 9 or k == ticks - 1:  # the runner drains every 10 ticks
            chunk = world.drain_samples()
            rows.append(chunk["rows"])
            events += chunk["events"]
            changes += chunk["config_changes"]
            recorder.sink(chunk)
    recorder.close()
    assert recorder.error is None, recorder.error
    return Session(path, np.concatenate(rows), events, changes, controller, delay_ms)
