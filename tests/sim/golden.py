"""Golden sessions of the 6-DOF world: scripted operator sessions whose full 1 kHz record, events and end
state (``tests/sim/golden/*.npz``), which every later tick must reproduce. Written when the tick became one
Python path, and again when a lift-off from the tissue came to stay released while the master is out.

Regenerate only on purpose (a change of the physics that the commit says): ``python -m tests.sim.golden``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from console.plant import tissue
from console.sim import commands as cmd
from console.sim.world import World

HERE = Path(__file__).resolve().parent / "golden"


def script(w: World, k: int, home: np.ndarray) -> None:
    """Free motion, pressing on the tissue, a delay change, a target beyond the workspace (refused poses),
    the clutch, an e-stop and its reset, a controller switch, the bound off and on, a stiffness change."""
    steps = {
        0: lambda: w.set_target(home + np.array([0.02, 0.01, 0.0])),
        300: lambda: w.set_target(home + np.array([0.0, 0.0, -0.06])),
        700: lambda: w.handle(cmd.PatchConfig({"delay_ms": {"forward": 40}})),
        900: lambda: w.set_target(home + np.array([0.2, 0.0, 0.1])),
        1300: lambda: (w.set_target(home + np.array([-0.01, 0.0, -0.01])), w.handle(cmd.Clutch(False))),
        1450: lambda: w.handle(cmd.Clutch(True)),
        1600: lambda: w.handle(cmd.EStop()),
        1700: lambda: w.handle(cmd.Reset()),
        1750: lambda: w.handle(cmd.Enable()),
        1800: lambda: w.handle(cmd.PatchConfig({"controller": "wave"})),
        1900: lambda: (
            w.set_target(home + np.array([0.01, -0.01, -0.07])),
            w.handle(cmd.PatchConfig({"safety": {"enabled": False}})),
        ),
        2050: lambda: w.handle(
            cmd.PatchConfig({"safety": {"enabled": True}, "tissue": {"stiffness_n_per_m": 600}})
        ),
    }
    if k in steps:
        steps[k]()


def surfaces() -> dict:
    return {
        "bump": None,  # the world's default tissue
        "paraboloid": tissue.ParaboloidPatch(
            origin_m=[0.0, 0.0, 0.125], R_fulcrum_patch=np.diag([1.0, -1.0, -1.0])
        ),
        "plane": tissue.Plane(point_m=[0.0, 0.0, 0.115], normal=[0.1, 0.0, -1.0]),
    }


TICKS = {"bump": 2200, "paraboloid": 2200, "plane": 2200}


def run(name: str) -> tuple[World, np.ndarray, list[dict]]:
    w = World()
    surface = surfaces()[name]
    if surface is not None:
        w.surface = surface
    home = w.master.position_m.copy()
    for k in range(TICKS[name]):
        script(w, k, home)
        w.step()
    rows = w.samples.rows[: w.samples.n].copy()
    return w, rows, [e.to_json() for e in w.events.events]


def end_state(w: World) -> np.ndarray:
    """What the record does not hold: the slave's joints, servo state and hydraulic lines at the end."""
    s = w.slave
    parts = [w.x_s, w.v_s, w.R_s.ravel(), w.f_tissue, w.f_applied, s.T_measured.ravel(), s.target,
             np.asarray(s._servo_x).ravel(), s.hydro.in_flight.buffer.ravel()]  # fmt: skip
    return np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])


def write(name: str) -> Path:
    w, rows, events = run(name)
    path = HERE / f"{name}.npz"
    np.savez_compressed(path, rows=rows, end=end_state(w), events=np.array(json.dumps(events)))
    return path


if __name__ == "__main__":
    for n in sys.argv[1:] or list(TICKS):
        print(write(n))
