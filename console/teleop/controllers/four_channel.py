"""Four-channel architecture (Lawrence 1993): ideal kinesthetic coupling and an impedance-shaped variant.

Sign convention: see ``_base``; Lawrence's master actuator force ``F_cm`` adds to the operator's, so
``F_m = -F_cm``. With impedances ``C(x) = m x'' + b x' + k x`` acting on a trajectory:

    F_cm = -Cm[x_m] - C4[x_s(t-T)] - c2 F_e(t-T) + c6 F_h
    F_s  = -Cs[x_s] + C1[x_m(t-T)] + c3 F_h(t-T) - c5 F_e

**four_channel** (ideal, Yokokohji & Yoshikawa; Lawrence): ``C1 = Z_s + Cs``, ``C4 = -(Z_m + Cm)``,
``c2 = 1 + c6``, ``c3 = 1 + c5`` with model impedances ``Z = M s + B`` of both devices and local PD
``Cm = Cs = Kd + Kp/s``. At T = 0 the two-port is ``H = [[0, 1], [-1, 0]]`` (a massless rigid rod, eq. 5.8),
which needs position, velocity, acceleration and force both ways and is marginally robust: the report's
reason for the practical form.

**four_channel_practical** (report 5.2.1, "a specified impedance rather than a rigid rod"): the devices are
coupled through a spring-damper ``Zc = Bc + Kc/s`` (``C1 = Cs = Zc``, ``C4 = -Zc``, ``Cm = Zc``) with force
feed-forward ``c2 = c3 = Kf``, no acceleration and no model. With ``Kf = 1`` it is transparent at low
frequency (Lawrence's "low-frequency transparency without acceleration transmission").
References: Lawrence 1993, IEEE T-RA 9(5), eqs. 8-21; Yokokohji & Yoshikawa 1994; Cavusoglu 1997 5.2.1.
"""

from __future__ import annotations

from console.teleop.controllers._base import KD, KF, KP, Controller, no_state, tag_of
from console.teleop.gains import GainSpec
from console.teleop.messages import F_SENSE, A, Local, V, X, pack

TAG_IDEAL = tag_of("four_channel")
TAG_PRACTICAL = tag_of("four_channel_practical")

IDEAL_GAINS = (
    KP,
    KD,
    GainSpec("m_master_kg", "kg", 0.0, 100.0, 0.5, "model mass of the master device"),
    GainSpec("b_master_n_s_per_m", "N s/m", 0.0, 1e3, 2.0, "model viscous damping of the master device"),
    GainSpec("m_slave_kg", "kg", 0.0, 100.0, 1.0, "model mass of the slave device"),
    GainSpec("b_slave_n_s_per_m", "N s/m", 0.0, 1e3, 5.0, "model viscous damping of the slave device"),
    GainSpec("c5", "1", -1.0, 10.0, 0.0, "slave local force feedback C5 (C3 = 1 + C5)"),
    GainSpec("c6", "1", -1.0, 10.0, 0.0, "master local force feedback C6 (C2 = 1 + C6)"),
)
PRACTICAL_GAINS = (
    GainSpec("kc_n_per_m", "N/m", 0.0, 2e5, 2000.0, "stiffness of the master-slave coupling"),
    GainSpec("bc_n_s_per_m", "N s/m", 0.0, 2e3, 60.0, "damping of the master-slave coupling"),
    KF,
)


def _ideal_master(g, state, local: Local, msg, dt):
    kp, kd = g["kp_n_per_m"], g["kd_n_s_per_m"]
    f_cm = (
        g["m_master_kg"] * msg[..., A]
        + g["b_master_n_s_per_m"] * msg[..., V]
        + kp * (msg[..., X] - local.x)
        + kd * (msg[..., V] - local.v)
        - (1.0 + g["c6"]) * msg[..., F_SENSE]
        + g["c6"] * local.f
    )
    f_m = -f_cm
    return f_m, pack(local, f_m, TAG_IDEAL), state


def _ideal_slave(g, state, local: Local, msg, dt):
    kp, kd = g["kp_n_per_m"], g["kd_n_s_per_m"]
    f_s = (
        g["m_slave_kg"] * msg[..., A]
        + g["b_slave_n_s_per_m"] * msg[..., V]
        + kp * (msg[..., X] - local.x)
        + kd * (msg[..., V] - local.v)
        + (1.0 + g["c5"]) * msg[..., F_SENSE]
        - g["c5"] * local.f
    )
    return f_s, pack(local, f_s, TAG_IDEAL), state


def _practical_master(g, state, local: Local, msg, dt):
    f_m = -(
        g["kc_n_per_m"] * (msg[..., X] - local.x)
        + g["bc_n_s_per_m"] * (msg[..., V] - local.v)
        - g["kf"] * msg[..., F_SENSE]
    )
    return f_m, pack(local, f_m, TAG_PRACTICAL), state


def _practical_slave(g, state, local: Local, msg, dt):
    f_s = (
        g["kc_n_per_m"] * (msg[..., X] - local.x)
        + g["bc_n_s_per_m"] * (msg[..., V] - local.v)
        + g["kf"] * msg[..., F_SENSE]
    )
    return f_s, pack(local, f_s, TAG_PRACTICAL), state


def lawrence_h(zm, zs, cm, cs, c1, c2, c3, c4, c5, c6, df, db):
    """h-parameters of the general four-channel loop (all arguments complex arrays over frequency)."""
    det = (1.0 + c6) * (zs + cs) - c4 * db * c3 * df
    h11 = ((zm + cm) * (zs + cs) + c4 * c1 * df * db) / det
    h12 = (c2 * db * (zs + cs) - c4 * db * (1.0 + c5)) / det
    h21 = -((1.0 + c6) * c1 * df + c3 * df * (zm + cm)) / det
    h22 = ((1.0 + c6) * (1.0 + c5) - c2 * c3 * df * db) / det
    return h11, h12, h21, h22


def _ideal_h(g, s, zm, zs, df, db):
    c = g["kd_n_s_per_m"] + g["kp_n_per_m"] / s
    zm_hat = g["m_master_kg"] * s + g["b_master_n_s_per_m"]
    zs_hat = g["m_slave_kg"] * s + g["b_slave_n_s_per_m"]
    c5, c6 = g["c5"], g["c6"]
    return lawrence_h(zm, zs, c, c, zs_hat + c, 1.0 + c6, 1.0 + c5, -(zm_hat + c), c5, c6, df, db)


def _practical_h(g, s, zm, zs, df, db):
    zc = g["bc_n_s_per_m"] + g["kc_n_per_m"] / s
    kf = g["kf"]
    return lawrence_h(zm, zs, zc, zc, zc, kf, kf, -zc, 0.0, 0.0, df, db)


IDEAL = Controller(
    name="four_channel",
    gains=IDEAL_GAINS,
    master_init=no_state,
    slave_init=no_state,
    master_step=_ideal_master,
    slave_step=_ideal_slave,
    linear_model=_ideal_h,
    summary="ideal kinesthetic coupling (Lawrence 4-channel): transparent at zero delay",
    needs_hand_force=True,
    needs_acceleration=True,
)

PRACTICAL = Controller(
    name="four_channel_practical",
    gains=PRACTICAL_GAINS,
    master_init=no_state,
    slave_init=no_state,
    master_step=_practical_master,
    slave_step=_practical_slave,
    linear_model=_practical_h,
    summary="4-channel through a spring-damper coupling with force feed-forward (no acceleration)",
    needs_hand_force=True,
)
