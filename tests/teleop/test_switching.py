"""Switching controller, gains and delay while running: no reset, no force jump (bumpless transfer)."""

import numpy as np
import pytest

from console.sim.onedof import OneDofPlant, simulate
from console.teleop.controllers import CONTROLLERS

N = 1600
K_SWITCH = 1000
RAMP = 0.03 * np.minimum(np.arange(N) / 600, 1.0)  # reach into 500 N/m tissue at 2 cm and stay
SOFT = OneDofPlant(x_wall_m=0.02, k_env_n_per_m=500.0)
#: Largest per-sample force change allowed around a switch (N): the contact forces here are 2-4 N, a
#: step would be all of it; the fade of TRANSFER_TAU_S = 50 ms spreads a 4 N difference to ~0.1 N/sample.
STEP_BOUND_N = 0.3


def largest_step(f: np.ndarray, start: int, stop: int) -> float:
    return float(np.abs(np.diff(f[start:stop, ..., 0], axis=0)).max())


@pytest.mark.parametrize("new", list(CONTROLLERS))
@pytest.mark.parametrize("old", ["pd", "kff", "wave", "four_channel"])
def test_switching_controller_in_contact_does_not_jump(old, new):
    r = simulate(
        old, n_steps=N, x_d=RAMP, plant=SOFT, delay_fwd=3, delay_bwd=3, switches=[(K_SWITCH, new, None)]
    )
    assert largest_step(r.f_m, K_SWITCH - 2, N) < STEP_BOUND_N
    assert largest_step(r.f_s, K_SWITCH - 2, N) < STEP_BOUND_N
    assert r.f_e[-1, 0] > 1.0, "still in contact"


def test_without_the_fade_the_same_switch_steps():
    """pd gives the master nothing, kff the contact force: a plain switch hands the operator a step."""
    kw = dict(n_steps=N, x_d=RAMP, plant=SOFT, delay_fwd=3, delay_bwd=3, switches=[(K_SWITCH, "kff", None)])
    abrupt = simulate("pd", transfer_tau_s=1e-9, **kw)
    smooth = simulate("pd", **kw)
    assert largest_step(abrupt.f_m, K_SWITCH - 2, K_SWITCH + 5) > 2.0
    assert largest_step(smooth.f_m, K_SWITCH - 2, K_SWITCH + 5) < STEP_BOUND_N
    # Once the offset has faded the master force is the new law's own, Kf F_e(t - T).
    assert smooth.f_m[-1, 0] == pytest.approx(smooth.f_e[-1 - 4, 0], rel=1e-3)


def test_gain_change_is_a_bumpless_switch_to_the_same_law():
    r = simulate(
        "kff",
        n_steps=N,
        x_d=RAMP,
        plant=SOFT,
        delay_fwd=3,
        delay_bwd=3,
        switches=[(K_SWITCH, "kff", {"kf": 2.0, "kp_n_per_m": 4000.0})],
    )
    assert largest_step(r.f_m, K_SWITCH - 2, N) < STEP_BOUND_N
    assert r.f_m[-1, 0] == pytest.approx(2.0 * r.f_e[-1 - 4, 0], rel=1e-3)


def test_switching_in_free_motion_keeps_tracking():
    t = np.arange(N) * 1e-3
    r = simulate(
        "pd",
        n_steps=N,
        x_d=0.02 * np.sin(2 * np.pi * t),
        plant=OneDofPlant(x_wall_m=1.0),
        delay_fwd=5,
        delay_bwd=5,
        switches=[(500, "wave", None), (1000, "four_channel_practical", None)],
    )
    assert largest_step(r.f_s, 0, N) < STEP_BOUND_N
    assert np.abs(r.x_m - r.x_s)[1200:].max() < 0.005


@pytest.mark.parametrize(("d0", "d1"), [(5, 150), (150, 5), (0, 100)])
def test_delay_change_while_running_keeps_the_slave_force_continuous(d0, d1):
    """The receiver holds while the delay grows and plays 2x while it shrinks: the slave's command never
    jumps, so the PD force changes by a fraction of a newton per sample. Jumping straight to the new delay
    (unbounded skipping) moves the command by 145 samples of motion at once: a step of several newtons."""
    t = np.arange(N) * 1e-3
    x_d = 0.02 * np.sin(2 * np.pi * t)
    kw = dict(n_steps=N, x_d=x_d, plant=OneDofPlant(x_wall_m=1.0), delay_fwd=d0, delay_bwd=d0)
    changed = simulate("pd", delay_changes=[(800, d1, d1)], **kw)
    assert largest_step(changed.f_s, 700, N) < 0.5
    assert np.all(np.isfinite(changed.x_s))
    if d1 < d0:
        jumped = simulate("pd", delay_changes=[(800, d1, d1)], max_skip=10_000, **kw)
        assert largest_step(jumped.f_s, 700, N) > 2.0
