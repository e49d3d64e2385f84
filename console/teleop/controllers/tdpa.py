"""Time-domain passivity observer and controller (Hannaford & Ryu 2002) as a layer over any controller.

One-port form (a virtual wall, a haptic rendering): the observer sums the energy the port has absorbed and
the controller adds just enough damping to give back a deficit,

    E(k) = E(k-1) + f(k-1) (x(k) - x(k-1))        (energy actually delivered over the last sample)
    alpha(k) = -E(k) / (v(k)^2 dt)  if E(k) < 0,  f(k) <- f(k) - alpha v(k)   (force on the device)

with ``f`` the force on the port's own variable. The same-sample product ``f(k) v(k) dt`` would miss the
energy a sampled stiff wall generates between samples (the force is held while the penetration changes), so
the observer always pairs the force held over a sample with the displacement it produced.

Two-port form over a delayed channel (time-domain passivity network, Artigas, Ryu et al.): each side splits
its port energy into input and output; the master sends its cumulative input ``E_m_in`` to the slave and the
slave sends ``E_s_in`` back in the ``PORT_E`` slot. Each side keeps its own output below what the other side
has put in, as it knew it one delay ago:

    W_s(k) = E_m_in(k - T_f) - E_s_out(k) >= 0,    W_m(k) = E_s_in(k - T_b) - E_m_out(k) >= 0

which makes the whole network (controller plus channel) passive for any, even varying, delay. Sign
convention: see ``_base`` (``F_m`` resists the operator, so the master outputs energy when ``F_m x_m' < 0``;
the slave outputs energy when ``F_s x_s' > 0``). A controller that gives the master no force (``pd``,
``rsc``) puts no energy in at the master, so under this layer its slave can only do as much work as the
environment returns: passivity of such a law is bought with tracking.
Where the energy is measured: each side's observer books what its own port did, the force held over the
last sample times the displacement it produced, and keeps its output below what the other side reported
putting in, one delay ago. The network energy a 1-DOF run reports (``energy_j``) sums the same products
(force held over a sample times the displacement it produced) over both ports. Why it can still dip below
zero with the layer on: the controller sees an output one sample after it happened and can then only stop
more of it, never take it back. Under KFF the master port takes energy in only against the felt force, so
in free space it takes none, while the slave's PD spends energy moving the slave: the slave's book,
``W_s = E_m_in(k - T_f) - E_s_out(k)``, is below zero from the first free-space sample on, and what each
sample's braking comes too late for stays. A larger cap brakes harder but does not shrink the deficit (at
2e3 N/m, 10 ms one way, 0.05 m/s: -0.013 J at alpha_max 100, -0.048 J at 500, -0.054 J at 1000; the cause
of that trend is not pinned down). On the 1-DOF approach task at 0.05 m/s (2e3-1e4 N/m, 10-50 ms one way)
the network ends 0.03-0.06 J below zero; a slow approach (2 mm/s) into the same tissue does not dip
(tests/teleop/test_tdpa.py).
References: Hannaford & Ryu 2002, IEEE T-RA 18(1); Ryu, Kwon & Hannaford 2004, IEEE T-RA 20(2); Artigas,
Ryu & Preusche 2010, Presence 19(5).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from console.teleop.controllers._base import Controller
from console.teleop.gains import GainSpec
from console.teleop.messages import F_ACT, PORT_E, Local

#: Largest cap the range admits: damping applied as a force held over a sample is itself stable only below
#: ``2 M / dt``; for the console's lighter device (0.5 kg, the master and the 6-DOF slave port) at 1 kHz
#: that is 1000 N s/m (a 1-DOF sweep with alpha_max = 2500 diverged to NaN).
ALPHA_MAX_LIMIT_N_S_PER_M = 2 * 0.5 / 1e-3
ALPHA_MAX = GainSpec(
    "alpha_max_n_s_per_m",
    "N s/m",
    0.0,
    ALPHA_MAX_LIMIT_N_S_PER_M,
    500.0,
    "cap on the passivity controller's added damping; at most 2 M / dt of the lighter device (0.5 kg, 1 kHz)",
)
#: Below this speed the passivity controller does not act: alpha = -E/(v^2 dt) would be unbounded.
V_EPS_M_PER_S = 1e-9


def observe(e: np.ndarray, f_prev: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """Energy absorbed by a one-port: ``e - f_prev dx`` where ``f_prev`` acted on the device over ``dx``."""
    return e - f_prev * dx


def damping(e: np.ndarray, v: np.ndarray, dt: float, alpha_max=np.inf) -> np.ndarray:
    """Hannaford-Ryu damping ``alpha >= 0`` that dissipates a deficit ``-e`` over the next sample."""
    v2 = v * v
    moving = v2 > V_EPS_M_PER_S**2
    alpha = np.where((e < 0) & moving, -e / (np.where(moving, v2, 1.0) * dt), 0.0)
    return np.minimum(alpha, alpha_max)


class SideState(NamedTuple):
    inner: object
    e_in: np.ndarray  # cumulative energy into the network at this port (J)
    e_out: np.ndarray  # cumulative energy out of the network at this port (J)
    x_prev: np.ndarray
    f_prev: np.ndarray  # force held over the last sample, after the passivity controller


def _split(e_in, e_out, de):
    return e_in + np.maximum(de, 0.0), e_out + np.maximum(-de, 0.0)


def with_tdpa(ctrl: Controller) -> Controller:
    """``ctrl`` with the two-port passivity layer on both sides; its name gets a ``+tdpa`` suffix."""
    if ctrl.name.endswith("+tdpa"):
        return ctrl
    gains = (*ctrl.gains, ALPHA_MAX)

    def master_init(g, local: Local, msg, f_prev=None):
        z = np.zeros_like(local.x)
        f0 = z.copy() if f_prev is None else np.array(f_prev, dtype=float)
        return SideState(ctrl.master_init(g, local, msg, f_prev), z, z.copy(), local.x.copy(), f0)

    def slave_init(g, local: Local, msg, f_prev=None):
        z = np.zeros_like(local.x)
        f0 = z.copy() if f_prev is None else np.array(f_prev, dtype=float)
        return SideState(ctrl.slave_init(g, local, msg, f_prev), z, z.copy(), local.x.copy(), f0)

    def master_step(g, st: SideState, local: Local, msg, dt):
        # Power in at the master port is F_m x_m'.
        e_in, e_out = _split(st.e_in, st.e_out, st.f_prev * (local.x - st.x_prev))
        f, out, inner = ctrl.master_step(g, st.inner, local, msg, dt)
        alpha = damping(msg[..., PORT_E] - e_out, local.v, dt, g["alpha_max_n_s_per_m"])
        f = f + alpha * local.v
        out[..., F_ACT] = f
        out[..., PORT_E] = e_in
        return f, out, SideState(inner, e_in, e_out, local.x.copy(), f)

    def slave_step(g, st: SideState, local: Local, msg, dt):
        # Power in at the slave port is -F_s x_s'.
        e_in, e_out = _split(st.e_in, st.e_out, -st.f_prev * (local.x - st.x_prev))
        f, out, inner = ctrl.slave_step(g, st.inner, local, msg, dt)
        alpha = damping(msg[..., PORT_E] - e_out, local.v, dt, g["alpha_max_n_s_per_m"])
        f = f - alpha * local.v
        out[..., F_ACT] = f
        out[..., PORT_E] = e_in
        return f, out, SideState(inner, e_in, e_out, local.x.copy(), f)

    return Controller(
        name=f"{ctrl.name}+tdpa",
        gains=gains,
        master_init=master_init,
        slave_init=slave_init,
        master_step=master_step,
        slave_step=slave_step,
        linear_model=None,
        summary=f"{ctrl.summary}, with the time-domain passivity layer",
        needs_hand_force=ctrl.needs_hand_force,
        needs_acceleration=ctrl.needs_acceleration,
    )
