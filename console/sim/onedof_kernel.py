"""The batched 1-DOF simulation's plain KFF run as one compiled kernel (:func:`console.sim.onedof.simulate`).

A sweep of KFF under fixed delays, with no switch, delay change, jitter, loss or safety hook, is the
common case of the report's comparisons. :func:`run_kff` runs it item by item over time, with the same
sampled plants, channel timing and law as the numpy loop of ``simulate`` and in the same order of
operations on each element, so with the same numbers (the tests hold the two to the bit):

- the master reads the slave message the backward channel delivered last sample, ``F_m = Kf F_e(t-T)``;
- the forward channel delivers the master message sent ``d_f`` samples ago (before that the initial
  message: the master at rest where it started);
- the slave's PD on the delayed master, ``F_s = Kp (x_m(t-T) - x_s) + Kd (x_m'(t-T) - x_s')``;
- both devices advance by their zero-order-hold coefficients, the slave's picked by the contact state at
  the start of the sample; the tissue force of eq. (6.4) (:func:`console.plant.tissue.spring_n`).

References: Cavusoglu 1997, sections 5.2.1-5.2.2.
"""

from __future__ import annotations

import numpy as np

from console._jit import kernel
from console.plant.tissue import spring_compiled

#: Rows of ``coef``: the master's ZOH ``(p11, p12, p21, p22, g1, g2)``, the slave's in contact, the slave's
#: free; then the hand's ``k_h, b_h, m_h``, the tissue's ``k_e, b_e, x_w, k_e x_w``, the gains ``Kp, Kd,
#: Kf``, the initial ``x_m, x_s``: one column per element.
CM, CS_CONT, CS_FREE, K_H, B_H, M_H, K_E, B_E, X_W, KX_W, KP, KD, KF, X0_M, X0_S, COEF_ROWS = (
    0, 6, 12, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30,
)  # fmt: skip
#: Rows of the record ``rec[:, row]``: as :class:`~console.sim.onedof.OneDofResult` names them.
R_XM, R_XS, R_VM, R_VS, R_FH, R_FM, R_FE, R_FS, R_ENERGY, REC_ROWS = range(10)


@kernel
def _env(x, v, k_e, b_e, x_w):
    """``(F_e, in contact)`` as ``simulate``'s ``env_force``: eq. (6.4), the world's tissue law."""
    f = spring_compiled(x - x_w, v, k_e, b_e)
    return f, f > 0


@kernel
def run_kff(u_h, coef, d_f, d_b, dt_s, record_every, rec):
    """Fill ``rec`` ``(n_records, REC_ROWS, N)`` for ``N`` elements over ``n_steps`` samples: ``u_h``
    ``(n_steps, N)`` the hand's held drive ``f_d + k_h x_d + b_h x_d'``, ``coef`` ``(COEF_ROWS, N)``, the
    delays ``d_f``, ``d_b`` ``(N,)`` in samples (>= 0)."""
    n_steps, n = u_h.shape
    inv_dt = 1.0 / dt_s
    x_m, x_s = coef[X0_M].copy(), coef[X0_S].copy()
    v_m, v_s, vm_prev, f_h, energy = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    f_e, contact = np.empty(n), np.zeros(n, dtype=np.bool_)
    for e in range(n):
        f_e[e], contact[e] = _env(x_s[e], 0.0, coef[K_E, e], coef[B_E, e], coef[X_W, e])
    rx_b = f_e.copy()  # the backward channel's last delivery: the slave's initial message, its F_e
    # Ring buffers of what was sent, one row per sample: the master's (x, v), the slave's F_e.
    L = max(d_f.max(), d_b.max()) + 1 if n else 1
    sent_x, sent_v, sent_f = np.empty((L, n)), np.empty((L, n)), np.empty((L, n))
    for k in range(n_steps):
        record = k % record_every == 0
        i = k // record_every
        slot = k % L
        for e in range(n):
            u = u_h[k, e]
            xm, vm, xs, vs, fe, touching = x_m[e], v_m[e], x_s[e], v_s[e], f_e[e], contact[e]
            if record:
                a_m = (vm - vm_prev[e]) * inv_dt
                f_h[e] = u - coef[K_H, e] * xm - coef[B_H, e] * vm - coef[M_H, e] * a_m
            # Master: Kf times the delivered environment force; its message into the forward channel.
            f_m = coef[KF, e] * rx_b[e]
            sent_x[slot, e], sent_v[slot, e] = xm, vm
            if k >= d_f[e]:
                j = (k - d_f[e]) % L
                mx, mv = sent_x[j, e], sent_v[j, e]
            else:  # the initial message: the master at rest where it started
                mx, mv = coef[X0_M, e], 0.0
            # Slave: PD on the delayed master; its message (F_e) into the backward channel.
            f_s = coef[KP, e] * (mx - xs) + coef[KD, e] * (mv - vs)
            sent_f[slot, e] = fe
            if k >= d_b[e]:
                rx_b[e] = sent_f[(k - d_b[e]) % L, e]
            if record:
                rec[i, R_XM, e], rec[i, R_XS, e], rec[i, R_VM, e], rec[i, R_VS, e] = xm, xs, vm, vs
                rec[i, R_FH, e], rec[i, R_FM, e], rec[i, R_FE, e], rec[i, R_FS, e] = f_h[e], f_m, fe, f_s
                rec[i, R_ENERGY, e] = energy[e]
            um = u - f_m
            xm_new = coef[CM, e] * xm + coef[CM + 1, e] * vm + coef[CM + 4, e] * um
            vm_new = coef[CM + 2, e] * xm + coef[CM + 3, e] * vm + coef[CM + 5, e] * um
            r = CS_CONT if touching else CS_FREE
            us = f_s + coef[KX_W, e] * (1.0 if touching else 0.0)
            xs_new = coef[r, e] * xs + coef[r + 1, e] * vs + coef[r + 4, e] * us
            vs_new = coef[r + 2, e] * xs + coef[r + 3, e] * vs + coef[r + 5, e] * us
            energy[e] = energy[e] + f_m * (xm_new - xm) - f_s * (xs_new - xs)
            vm_prev[e] = vm
            x_m[e], v_m[e], x_s[e], v_s[e] = xm_new, vm_new, xs_new, vs_new
            f_e[e], contact[e] = _env(xs_new, vs_new, coef[K_E, e], coef[B_E, e], coef[X_W, e])
