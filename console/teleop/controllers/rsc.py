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
    tag_of,
)
from console.teleop.controllers.pd import slave_h
from console.teleop.messages import F_SENSE, Local, V, X, pack


class SlaveState(NamedTuple):
    x_c: np.ndarray  # compliance offset (m), positive backs the slave off the contact


def slave_init(gains, local: Local, msg, f_prev=None) -> SlaveState:
    # Start at the filter's equilibrium for the force measured now: no step in x_ref at the switch.
    return SlaveState(local.f / gains["kc_n_per_m"])


def slave_law(g, master, slave, x_c, a):
    """Remote site compliance (Cavusoglu 1997, section 5.2.1): ``(F_s, x_c next)`` from the gains
    ``g = (Kp, Kd, Kc, Bc)``, the delayed master ``(x_m, v_m)``, the slave ``(x_s, v_s, F_e)``, the
    compliance offset ``x_c`` and its decay over the sample ``a = exp(-Kc dt / Bc)``: the PD tracks the master
    backed off by ``x_c``, which follows ``F_e / Kc`` with time constant ``Bc / Kc``. Plain arithmetic: arrays
    (a batch) and floats (one axis) alike, the one form of the law."""
    kp, kd, kc, bc = g
    x_m, v_m = master
    x, v, f = slave
    v_c = (f - kc * x_c) / bc
    f_s = kp * ((x_m - x) - x_c) + kd * ((v_m - v) - v_c)
    return f_s, a * x_c + (1.0 - a) * f / kc


def _slave(tag):
    def slave_step(gains, state: SlaveState, local: Local, msg, dt):
        g = (gains["kp_n_per_m"], gains["kd_n_s_per_m"], gains["kc_n_per_m"], gains["bc_n_s_per_m"])
        decay = -g[2] * dt / g[3]
        if all(type(k) is float for k in g) and float_axes(msg, local.x, local.v, local.f, state.x_c):
            # One unbatched record: axis by axis in floats (a dozen array operations on three values cost
            # several times the arithmetic), the same law and so the same numbers.
            a = math.exp(decay)
            axes = zip(msg[:, X].tolist(), msg[:, V].tolist(), local.x.tolist(), local.v.tolist(),
                       local.f.tolist(), state.x_c.tolist(), strict=True)  # fmt: skip
            out = [slave_law(g, (mx, mv), (x, v, f), c, a) for mx, mv, x, v, f, c in axes]
            f_s, x_c = np.array([o[0] for o in out]), np.array([o[1] for o in out])
        else:
            a = math.exp(decay) if type(decay) is float else np.exp(decay)
            f_s, x_c = slave_law(g, (msg[..., X], msg[..., V]), (local.x, local.v, local.f), state.x_c, a)
        return f_s, pack(local, f_s, tag), SlaveState(x_c)

    return slave_step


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
