"""Position-error force feedback, PEFF (report 5.2.1, figure 5.6).

Slave: PD on the delayed master. Master: ``F_m = Kf [Kp (x_m - x_s(t-T)) + Kd (x_m' - x_s'(t-T))]``, the
same PD run on the master side against the delayed slave. Sign convention: see ``_base``.
References: Cavusoglu 1997 section 5.2.1; Das, Zak, Kim & Sheridan 1992 (KFF/PEFF/RSC comparison).
"""

from __future__ import annotations

from console.teleop.controllers._base import KD, KF, KP, Controller, no_state, slave_pd, tag_of
from console.teleop.controllers.pd import slave_h
from console.teleop.messages import Local, V, X, pack

TAG = tag_of("peff")
GAINS = (KP, KD, KF)


def master_step(gains, state, local: Local, msg, dt):
    e = gains["kp_n_per_m"] * (local.x - msg[..., X]) + gains["kd_n_s_per_m"] * (local.v - msg[..., V])
    f_m = gains["kf"] * e
    return f_m, pack(local, f_m, TAG), state


def slave_step(gains, state, local: Local, msg, dt):
    f_s = slave_pd(gains, local, msg)
    return f_s, pack(local, f_s, TAG), state


def linear_model(gains, s, zm, zs, df, db):
    c = gains["kd_n_s_per_m"] + gains["kp_n_per_m"] / s
    kf = gains["kf"]
    h21, h22 = slave_h(gains, s, zs, df)
    # F_m = kf C (V_m - db V_s) with V_s = -h21 V_m - h22 F_e.
    return zm + kf * c * (1 + db * h21), kf * c * db * h22, h21, h22


CONTROLLER = Controller(
    name="peff",
    gains=GAINS,
    master_init=no_state,
    slave_init=no_state,
    master_step=master_step,
    slave_step=slave_step,
    linear_model=linear_model,
    summary="position-error force feedback: the master feels the PD error against the delayed slave",
)
