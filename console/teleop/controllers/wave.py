"""Wave variables (passive communication), report 5.2.1 figure 5.7; Niemeyer & Slotine 1991/2004.

Sign convention: see ``_base``; the master port is ``(x_m', F_m)`` and the slave port ``(x_sd', F_s)``, both
counting power into the channel at the master and out of it at the slave. With wave impedance ``b``:

    u = (b x' + F) / sqrt(2b),   v = (b x' - F) / sqrt(2b),   x' = (u + v) / sqrt(2b),   F = sqrt(b/2) (u - v)

(the sqrt(2b) form; a published variant divides by 2b and is neither passive nor dimensionally right).
Power ``F x' = (u^2 - v^2) / 2``, so with ``u_s(t) = u_m(t - T)``, ``v_m(t) = v_s(t - T)`` the channel stores
``E = 1/2 int_{t-T}^{t} (u_m^2 + v_s^2) >= 0`` for any constant T.

Master (velocity in, force out): ``F_m = b x_m' - sqrt(2b) v_m``, ``u_m = sqrt(2b) x_m' - v_m``.
Slave: the wave gives a velocity command ``x_sd' = (sqrt(2b) u_s - F_s) / b``; a PD drives the slave to
``x_sd`` and its force closes the port: ``F_s = Kp (x_sd - x_s) + Kd (x_sd' - x_s')`` solved together with
the command (no algebraic loop left), ``v_s = u_s - sqrt(2/b) F_s``. ``Kd -> inf`` with ``Kp = 0`` is the pure
"slave is a damper b" form.

Energy reservoir: each message carries the sender's cumulative wave energy ``sum w^2/2 dt``; a receiver never
lets the energy of the waves it uses exceed it, scaling a wave down when a repeat (hold on loss, delay growth)
would output energy that was never sent. This keeps the channel passive under jitter, loss and delay changes,
not only for constant T.

Switching in: messages written by another controller (in flight at a switch) carry no wave, so the receiver
forms one from the sender's velocity and the force the wave loop will settle to, the slave's actuator force
(``F_s`` in steady state is what both ports carry): the master uses the slave's ``F_ACT``, the slave its own
last force. The waves the new law then sends match these, so its signals do not step when they arrive.
References: Niemeyer & Slotine 1991, IEEE J. Oceanic Eng. 16(1); Niemeyer & Slotine 2004 (variable delay).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from console.teleop.controllers._base import Controller, tag_of
from console.teleop.gains import GainSpec
from console.teleop.messages import F_ACT, TAG, WAVE, WAVE_E, Local, V, pack

TAG_WAVE = tag_of("wave")
GAINS = (
    GainSpec("b_n_s_per_m", "N s/m", 0.1, 1e4, 20.0, "wave impedance: felt stiffness b/T, felt mass b T"),
    GainSpec("kp_n_per_m", "N/m", 0.0, 2e5, 2000.0, "slave PD position gain towards the wave command"),
    GainSpec("kd_n_s_per_m", "N s/m", 0.0, 1e6, 200.0, "slave PD velocity gain towards the wave command"),
)


class MasterState(NamedTuple):
    e_used: np.ndarray  # energy of the backward waves output so far (J)
    e_sent: np.ndarray  # energy of the forward waves sent so far (J)


class SlaveState(NamedTuple):
    x_sd: np.ndarray  # slave position command integrated from the wave (m)
    e_used: np.ndarray
    e_sent: np.ndarray
    f_last: np.ndarray  # the law's force at the previous sample (N)


#: Roundoff allowance of the reservoir, relative to the energy sent so far: the receiver's running sum and
#: the sender's add the same numbers in the same order, but agree only to the last bits.
ROUNDOFF = 4 * np.finfo(float).eps


def _received(msg, synth, e_used, dt):
    """Incoming wave after the energy reservoir, and the updated used energy.

    ``synth(msg)`` forms the wave of a message no wave controller wrote (only called if there is one)."""
    half_dt = 0.5 * dt
    tag = msg[..., TAG]
    sent = msg[..., WAVE_E]
    if (tag == TAG_WAVE).all():
        tagged = True
        w = msg[..., WAVE]
    else:
        tagged = tag == TAG_WAVE
        w = np.where(tagged, msg[..., WAVE], synth())
        sent = np.where(tagged, sent, np.inf)
    used = e_used + half_dt * w * w
    over = used > sent * (1.0 + ROUNDOFF)  # energies are sums of squares: never negative
    if over.any():
        avail = np.maximum(sent - e_used, 0.0)
        inc = half_dt * w * w
        w = np.where(over, w * np.sqrt(avail / np.where(over, inc, 1.0)), w)
        used = e_used + half_dt * w * w
    return w, used if tagged is True else np.where(tagged, used, e_used)


def master_init(gains, local: Local, msg, f_prev=None) -> MasterState:
    z = np.zeros_like(local.x)
    return MasterState(z, z.copy())


def slave_init(gains, local: Local, msg, f_prev=None) -> SlaveState:
    """Start the command at the slave, offset so that the PD continues ``f_prev`` for the wave now in."""
    z = np.zeros_like(local.x)
    f0 = z.copy() if f_prev is None else np.broadcast_to(np.asarray(f_prev, dtype=float), z.shape).copy()
    x_sd = local.x.copy()
    b, kp, kd = gains["b_n_s_per_m"], gains["kp_n_per_m"], gains["kd_n_s_per_m"]
    if np.any(kp > 0):
        r = np.sqrt(2.0 * b)
        u = np.where(msg[..., TAG] == TAG_WAVE, msg[..., WAVE], (b * msg[..., V] + f0) / r)
        push = f0 * (1.0 + kd / b) - kd * (r * u / b - local.v)
        x_sd = x_sd + np.where(kp > 0, push / np.where(kp > 0, kp, 1.0), 0.0)
    return SlaveState(x_sd, z, z.copy(), f0)


def master_step(gains, state: MasterState, local: Local, msg, dt):
    b = gains["b_n_s_per_m"]
    r = np.sqrt(2.0 * b)
    v_m, e_used = _received(msg, lambda: (b * msg[..., V] - msg[..., F_ACT]) / r, state.e_used, dt)
    rv = r * local.v
    f_m = b * local.v - r * v_m
    u_m = rv - v_m
    e_sent = state.e_sent + (0.5 * dt) * u_m * u_m
    return f_m, pack(local, f_m, TAG_WAVE, u_m, e_sent), MasterState(e_used, e_sent)


def slave_step(gains, state: SlaveState, local: Local, msg, dt):
    b, kp, kd = gains["b_n_s_per_m"], gains["kp_n_per_m"], gains["kd_n_s_per_m"]
    r = np.sqrt(2.0 * b)
    u_s, e_used = _received(msg, lambda: (b * msg[..., V] + state.f_last) / r, state.e_used, dt)
    # F_s = (Kp (x_sd - x_s) + Kd (sqrt(2b) u / b - x_s')) / (1 + Kd / b): the PD and the wave together.
    den = 1.0 + kd / b
    f_s = (kp / den) * (state.x_sd - local.x) + (kd * r / (b * den)) * u_s - (kd / den) * local.v
    v_s = u_s - (2.0 / r) * f_s
    e_sent = state.e_sent + (0.5 * dt) * v_s * v_s
    # x_sd' = (sqrt(2b) u_s - F_s) / b, integrated over the sample.
    new = SlaveState(state.x_sd + (dt / b) * (r * u_s - f_s), e_used, e_sent, f_s)
    return f_s, pack(local, f_s, TAG_WAVE, v_s, e_sent), new


def linear_model(gains, s, zm, zs, df, db):
    """h-parameters of master device + wave channel + PD slave (eliminated by hand, see module docstring)."""
    b = gains["b_n_s_per_m"]
    c = gains["kd_n_s_per_m"] + gains["kp_n_per_m"] / s
    r = np.sqrt(2.0 / b)
    zk = b * c / (b + c)  # wave damper b in series with the slave PD
    alpha = zk * r / (zs + zk)  # x_s' per u_s
    beta = -1.0 / (zs + zk)  # x_s' per F_e
    rho = 1.0 - 2.0 * zk / b + r * zk * alpha  # v_s per u_s
    sigma = r * zk * beta  # v_s per F_e
    den = 1.0 + df * db * rho
    us_v, us_f = df * np.sqrt(2.0 * b) / den, -df * db * sigma / den
    vs_v, vs_f = rho * us_v, rho * us_f + sigma
    h11 = zm + b - np.sqrt(2.0 * b) * db * vs_v
    h12 = -np.sqrt(2.0 * b) * db * vs_f
    return h11, h12, -alpha * us_v, -(alpha * us_f + beta)


CONTROLLER = Controller(
    name="wave",
    gains=GAINS,
    master_init=master_init,
    slave_init=slave_init,
    master_step=master_step,
    slave_step=slave_step,
    linear_model=linear_model,
    summary="wave variables: passive channel for any delay, felt stiffness b/T",
)
