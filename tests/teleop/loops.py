"""Test helper: run a controller's two sides through two channels with a scripted master and slave."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from console.teleop import channel as chan
from console.teleop.controllers import get_controller, validate_gains
from console.teleop.messages import Local, initial_message

DT = 1e-3


def couple(
    name: str,
    gains: dict | None,
    master: Callable[[int], tuple[float, float, float]],
    slave: Callable[[float, float, float], tuple[float, float]] | None,
    n: int,
    d_fwd: int,
    d_bwd: int,
    *,
    changes: dict | None = None,
    channel_kw: dict | None = None,
    m_slave_kg: float = 1.0,
    k_env_n_per_m: float = 0.0,
) -> dict[str, np.ndarray]:
    """Master position/velocity/acceleration scripted by ``master(k)``; the slave either clamped
    (``slave=None``: rigid contact, the measured force is the slave's own) or a mass on a spring-loaded
    ground integrated semi-implicitly. Returns per-sample arrays of forces and slave-state data."""
    ctrl = get_controller(name)
    g = validate_gains(ctrl.name, gains)
    z = np.zeros(1)
    loc_m, loc_s = Local(z, z, z, z), Local(z, z, z, z)
    kw = dict(capacity_samples=max([d_fwd, d_bwd, *(v for c in (changes or {}).values() for v in c)]))
    kw.update(channel_kw or {})
    ch_f = chan.make_channel(initial_message(loc_m), d_fwd, **kw)
    ch_b = chan.make_channel(initial_message(loc_s), d_bwd, **kw)
    rx_b, rx_f = initial_message(loc_s), initial_message(loc_m)
    sm, ss = ctrl.master_init(g, loc_m, rx_b), ctrl.slave_init(g, loc_s, rx_f)
    x_s = v_s = f_e = 0.0
    out = {key: np.zeros(n) for key in ("x_m", "v_m", "f_m", "f_s", "x_s", "v_s", "f_e")}
    states = []
    for k in range(n):
        if changes and k in changes:
            chan.set_delay(ch_f, changes[k][0])
            chan.set_delay(ch_b, changes[k][1])
        x, v, a = master(k)
        loc_m = Local(np.array([x]), np.array([v]), np.array([a]), z)
        f_m, tx, sm = ctrl.master_step(g, sm, loc_m, rx_b, DT)
        rx_f = chan.step(ch_f, tx)
        loc_s = Local(np.array([x_s]), np.array([v_s]), z, np.array([f_e]))
        f_s, tx_b, ss = ctrl.slave_step(g, ss, loc_s, rx_f, DT)
        rx_b = chan.step(ch_b, tx_b)
        states.append(ss)
        out["x_m"][k], out["v_m"][k], out["f_m"][k], out["f_s"][k] = x, v, f_m[0], f_s[0]
        out["x_s"][k], out["v_s"][k], out["f_e"][k] = x_s, v_s, f_e
        if slave is None:
            f_e = float(f_s[0])  # rigid: the ground takes whatever the slave pushes
        else:
            x_s, v_s = slave(x_s, v_s, float(f_s[0]))
            f_e = k_env_n_per_m * x_s
    out["states"] = states
    return out


def mass_on_spring(m_kg: float, k_n_per_m: float, dt: float = DT):
    """Semi-implicit Euler of ``m x'' = f - k x`` (energy-stable for the stiffnesses used in the tests)."""

    def step(x, v, f):
        v = v + dt * (f - k_n_per_m * x) / m_kg
        return x + dt * v, v

    return step
