"""The sustained-oscillation warning: a limit cycle is flagged with its cause, contact and decaying rings are
not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.sim import commands as cmd
from console.sim.oscillation import HOLD_S, OscillationWatch, cause
from console.sim.world import World
from console.ui.status import status_markdown


def _feed(signal, rate_hz: float = 100.0, seconds: float = 3.0) -> tuple[OscillationWatch, list[bool]]:
    watch, flags = OscillationWatch(), []
    for i in range(int(seconds * rate_hz)):
        t = i / rate_hz
        flags.append(watch.update(t, signal(t)))
    return watch, flags


def test_a_sustained_swing_is_flagged_with_its_frequency():
    watch, flags = _feed(lambda t: 3.0 + 2.0 * math.sin(2 * math.pi * 8.0 * t))
    assert flags[-1] and not flags[50]  # not before a window has been seen
    assert watch.frequency_hz == pytest.approx(8.0, rel=0.15) and watch.swing_n == pytest.approx(
        4.0, rel=0.05
    )


@pytest.mark.parametrize(
    "signal",
    [
        lambda t: 4.0,  # steady contact
        lambda t: 4.0 + 0.05 * math.sin(2 * math.pi * 8.0 * t),  # sensor-sized ripple
        lambda t: 4.0 * t,  # pressing harder
        lambda t: 3.0 + 2.0 * math.exp(-3.0 * t) * math.sin(2 * math.pi * 8.0 * t),  # a ring that dies out
    ],
)
def test_contact_and_decaying_rings_are_not_flagged(signal):
    _, flags = _feed(signal)
    assert not any(flags[-100:])


def test_the_warning_holds_briefly_then_clears():
    watch = OscillationWatch()
    t = 0.0
    while t < 2.0:
        watch.update(t, 3.0 + 2.0 * math.sin(2 * math.pi * 8.0 * t))
        t += 0.01
    assert watch.active(t)
    while t < 2.0 + 1.5 + HOLD_S:
        watch.update(t, 3.0)
        t += 0.01
    assert not watch.active(t)


def test_the_cause_names_the_margin_it_is_past():
    beyond = cause("kff", {}, 5000.0, 200.0, 1e-3, safety_active=False)
    assert "beyond kff on 5000 N/m's stability margin" in beyond and "kff_rsc, wave" in beyond
    inside = cause("kff_rsc", {}, 500.0, 0.0, 1e-3, safety_active=True)
    assert "force bound is cycling" in inside
    quiet = cause("kff_rsc", {}, 500.0, 0.0, 1e-3, safety_active=False)
    assert "rings inside its" in quiet and "margin" in quiet


def _pressed(controller: str, delay_ms: int, stiffness: float, press_m: float, seconds: float = 8.0) -> list:
    w = World()
    delays = {"forward": delay_ms, "backward": delay_ms}
    w.handle(cmd.PatchConfig({"controller": controller, "delay_ms": delays, "safety": {"enabled": False},
                              "tissue": {"stiffness_n_per_m": stiffness}}))  # fmt: skip
    w.handle(cmd.SetMasterTarget(tuple(w.target_p - np.array([0.0, 0.0, press_m])), (1.0, 0.0, 0.0, 0.0)))
    snaps = []
    for i in range(int(seconds / w.params.dt_s)):
        w.step()
        if i % 10 == 0:
            snaps.append(w.snapshot())
    return snaps


@pytest.mark.slow
def test_kff_bouncing_under_a_long_delay_is_flagged_in_the_state_and_the_status():
    """KFF with 100 ms each way on 5000 N/m tissue bounces on it while the mode says "following"."""
    snaps = _pressed("kff", 100, 5000.0, 0.05)
    last = snaps[-1]
    assert last["mode"] == "following" and last["oscillation"]["active"]
    assert "beyond kff on 5000 N/m's stability margin" in last["oscillation"]["cause"]
    assert "OSCILLATING at" in status_markdown(last)
    forces = [np.linalg.norm(s["forces"]["environment_n"]) for s in snaps[-150:]]
    assert max(forces) - min(forces) > 1.0  # what it flags is there


@pytest.mark.slow
def test_steady_pressing_is_not_flagged():
    snaps = _pressed("kff_rsc", 0, 500.0, 0.12)
    assert not any(s["oscillation"]["active"] for s in snaps)
    assert np.linalg.norm(snaps[-1]["forces"]["environment_n"]) > 1.0  # in contact all along the end
