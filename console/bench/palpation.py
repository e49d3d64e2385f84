"""Benchmark rows for palpation: the contact and pressure over the tool's 8 x 8 face (the loop presses every
tick of a palpation scene), and the tactile loop's share of a tick (contact, taxels, the backward channel,
the stiffness map every tenth tick)."""

from __future__ import annotations

import numpy as np

from console.bench import best_of, row


@row("palpation: contact + pressure, 8x8 face", unit="us", op="<=", target=50.0, group="palpation")
def press_8x8() -> float:
    from console.plant import palpation as palp

    presser = palp.Presser(palp.Patch(palp.scene_inclusions("two-inclusions")), palp.Face())
    p, R = np.array([0.002, -0.001, 0.003]), np.eye(3)

    def press() -> None:
        presser.press(500.0, p, R)

    return best_of(press, repeat=7, number=2000) * 1e6


@row("palpation: tactile loop share of a tick", unit="us", op="<=", target=50.0, group="palpation")
def tactile_tick() -> float:
    from console.sim.commands import SetTissueScene
    from console.sim.world import World

    w = World()
    w.handle(SetTissueScene({"scene": "single-inclusion"}))
    rig = w.palpation
    assert rig is not None
    tip = np.array([0.004, -0.003, 0.114])

    def tick():  # the world's tick count advances as a tick's would (the map updates every tenth)
        rig.touch(tip, 500.0)
        rig.after_tick(w)
        w.tick += 1

    return best_of(tick, repeat=7, number=2000) * 1e6
