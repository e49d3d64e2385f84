"""Position control without force feedback (report 5.2.1, figure 5.3).

``F_s = Kp (x_m(t-T) - x_s) + Kd (x_m'(t-T) - x_s')``, ``F_m = 0``. Sign convention: see ``_base``.
References: Cavusoglu 1997 section 5.2.1; Hannaford 1989 (two-port model).
"""

from __future__ import annotations

import numpy as np

from console.teleop.controllers._base import KD, KP, Controller, no_state, slave_pd, tag_of
from console.teleop.messages import Local, pack

TAG = tag_of("pd")
GAINS = (KP, KD)


def master_step(gains, state, local: Local, msg, dt):
    f_m = np.zeros_like(local.x)
    return f_m, pack(local, f_m, TAG), state


def slave_step(gains, state, local: Local, msg, dt):
    f_s = slave_pd(gains, local, msg)
    return f_s, pack(local, f_s, TAG), state


def slave_h(gains, s, zs, df):
    """Slave-side h21, h22 of a PD slave: ``x_s' = (C df x_m' - F_e) / (Z_s + C)``, ``C = Kd + Kp/s``."""
    c = gains["kd_n_s_per_m"] + gains["kp_n_per_m"] / s
    return -c * df / (zs + c), 1.0 / (zs + c)


def linear_model(gains, s, zm, zs, df, db):
    h21, h22 = slave_h(gains, s, zs, df)
    return zm + 0 * s, 0 * s, h21, h22


CONTROLLER = Controller(
    name="pd",
    gains=GAINS,
    master_init=no_state,
    slave_init=no_state,
    master_step=master_step,
    slave_step=slave_step,
    linear_model=linear_model,
    summary="position PD on the slave, no force feedback",
)
