"""Remote site compliance, RSC, alone and with kinesthetic force feedback, KFF+RSC (report 5.2.1, fig. 5.4).

The slave softens the delayed master command locally with the measured force:
``x_ref = x_m(t-T) - x_c``, ``Kc x_c + Bc x_c' = F_e``, i.e. ``x_ref = x_m(t-T) - F_e / (Kc + Bc s)``, and
tracks it with the PD. RSC gives the master no force (``F_m = 0``); KFF+RSC adds ``F_m = Kf F_e(t-T)``, the
literature's recommendation for delays up to 0.5-1 s. Sign convention: see ``_base``.

The compliance filter is stepped exactly for a force held over the sample
(``x_c+ = a x_c + (1 - a) F_e / Kc``, ``a = exp(-Kc dt / Bc)``), so it is stable for any gains.
References: Cavusoglu 1997 section 5.2.1-5.2.2; Kim, Hannaford & Bejczy 1992.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from console.teleop.controllers._base import (
    BC,
    KC,
    KD,
    KF,
    KP,
    Controller,
    float_axes,
    no_state,
    slave_pd,
    tag_of,
)
from console.teleop.controllers.pd import slave_h
from console.teleop.messages import F_SENSE, Local, V, X, pack


class SlaveState(NamedTuple):
    x_c: np.ndarray  # compliance offset (m), positive backs the slave off the contact


def slave_init(gains, local: Local, msg, f_prev=None) -> SlaveState:
    # Start at the filter's equilibrium for the force measured now: no step in x_ref at the switch.
    return SlaveState(local.f / gains["kc_n_per_m"])


def _slave(tag):
    def slave_step(gains, state: SlaveState, local: Local, msg, dt):
        kp, kd = gains["kp_n_per_m"], gains["kd_n_s_per_m"]
        kc, bc = gains["kc_n_per_m"], gains["bc_n_s_per_m"]
        scalar = type(kp) is type(kd) is type(kc) is type(bc) is float
        if scalar and float_axes(msg, local.x, local.v, local.f, state.x_c):
            f_s, x_c = _slave_floats(kp, kd, kc, bc, local, msg, state.x_c, dt)
        else:
            v_c = (local.f - kc * state.x_c) / bc
            f_s = slave_pd(gains, local, msg, state.x_c, v_c)
            decay = -kc * dt / bc
            a = (
                math.exp(decay) if type(decay) is float else np.exp(decay)
            )  # scalar gains: no array round trip
            x_c = a * state.x_c + (1.0 - a) * local.f / kc
        return f_s, pack(local, f_s, tag), SlaveState(x_c)

    return slave_step


def _slave_floats(kp, kd, kc, bc, local: Local, msg, x_c, dt):
    """The slave law above (Cavusoglu 1997, section 5.2.1) for one unbatched record, axis by axis in floats
    and in the same order of operations, so with the same results: a dozen array operations on three values
    cost several times the arithmetic."""
    a = math.exp(-kc * dt / bc)
    b = 1.0 - a
    f_s, x_c_new = [], []
    for mx, mv, x, v, f, c in zip(
        msg[:, X].tolist(),
        msg[:, V].tolist(),
        local.x.tolist(),
        local.v.tolist(),
        local.f.tolist(),
        x_c.tolist(),
        strict=True,
    ):
        f_s.append(kp * (mx - x - c) + kd * (mv - v - (f - kc * c) / bc))
        x_c_new.append(a * c + b * f / kc)
    return np.array(f_s), np.array(x_c_new)


def _rsc_master(gains, state, local: Local, msg, dt):
    f_m = np.zeros_like(local.x)
    return f_m, pack(local, f_m, TAG_RSC), state


def _kff_rsc_master(gains, state, local: Local, msg, dt):
    f_m = gains["kf"] * msg[..., F_SENSE]
    return f_m, pack(local, f_m, TAG_KFF_RSC), state


def _slave_h(gains, s, zs, df):
    c = gains["kd_n_s_per_m"] + gains["kp_n_per_m"] / s
    c_c = gains["bc_n_s_per_m"] + gains["kc_n_per_m"] / s
    h21, h22 = slave_h(gains, s, zs, df)
    return h21, h22 * (1.0 + c / c_c)


def _rsc_h(gains, s, zm, zs, df, db):
    h21, h22 = _slave_h(gains, s, zs, df)
    return zm + 0 * s, 0 * s, h21, h22


def _kff_rsc_h(gains, s, zm, zs, df, db):
    h21, h22 = _slave_h(gains, s, zs, df)
    return zm + 0 * s, gains["kf"] * db, h21, h22


TAG_RSC = tag_of("rsc")
TAG_KFF_RSC = tag_of("kff_rsc")

RSC = Controller(
    name="rsc",
    gains=(KP, KD, KC, BC),
    master_init=no_state,
    slave_init=slave_init,
    master_step=_rsc_master,
    slave_step=_slave(TAG_RSC),
    linear_model=_rsc_h,
    summary="remote site compliance: the slave yields to the measured force, no force feedback",
)

KFF_RSC = Controller(
    name="kff_rsc",
    gains=(KP, KD, KF, KC, BC),
    master_init=no_state,
    slave_init=slave_init,
    master_step=_kff_rsc_master,
    slave_step=_slave(TAG_KFF_RSC),
    linear_model=_kff_rsc_h,
    summary="kinesthetic force feedback with remote site compliance",
)
