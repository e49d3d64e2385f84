"""Kinesthetic force feedback, KFF (report 5.2.1, figure 5.5).

Slave: PD on the delayed master. Master: ``F_m = Kf F_e(t-T)`` from the slave's force sensor. Known to go
unstable under delay on stiff contact (Lawn & Hannaford report trouble from 60 ms). Sign convention: see
``_base``. References: Cavusoglu 1997 section 5.2.1-5.2.2; Lawn & Hannaford 1993.
"""

from __future__ import annotations

from console.teleop.controllers._base import KD, KF, KP, Controller, no_state, slave_pd, tag_of
from console.teleop.controllers.pd import slave_h
from console.teleop.messages import F_SENSE, Local, pack

TAG = tag_of("kff")
GAINS = (KP, KD, KF)


def master_step(gains, state, local: Local, msg, dt):
    f_m = gains["kf"] * msg[..., F_SENSE]
    return f_m, pack(local, f_m, TAG), state


def slave_step(gains, state, local: Local, msg, dt):
    f_s = slave_pd(gains, local, msg)
    return f_s, pack(local, f_s, TAG), state


def linear_model(gains, s, zm, zs, df, db):
    h21, h22 = slave_h(gains, s, zs, df)
    return zm + 0 * s, gains["kf"] * db, h21, h22


CONTROLLER = Controller(
    name="kff",
    gains=GAINS,
    master_init=no_state,
    slave_init=no_state,
    master_step=master_step,
    slave_step=slave_step,
    linear_model=linear_model,
    summary="kinesthetic force feedback: the master feels the delayed measured environment force",
)
