"""Exact sampled integration of the 1-DOF contact model of the report, eqs. (6.4)-(6.5).

``m x'' + k max(x, 0) = tau`` with ``x`` the penetration into the wall (positive inside, so the contact force
is ``F = k max(x, 0)``) and ``tau`` held constant over each step (zero-order hold). Free flight is a parabola
and contact a harmonic oscillation about ``tau / k``; the step is split at every wall crossing and each piece
is solved in closed form, so the force seen by the safety law comes from the true continuous plant and not
from an integrator that would blur the very sample effects the law has to survive. The step also returns the
extreme penetration reached inside the step, so peaks between samples are not missed.

Vectorized over a leading batch axis (``k`` may differ per element, which is how the property tests draw the
disturbance). This is the report's idealized plant for the safety layer's own scenarios and tests; the
console's full slave plant lives elsewhere.

References: Cavusoglu 1997, section 6.2, eqs. (6.4)-(6.5).
"""

from __future__ import annotations

import math

import numpy as np

#: Pieces per step at most: a step holds at most a landing and a lift-off at these rates, the spare pieces
#: absorb grazing contacts; a leftover (never seen in practice) is integrated as one more piece.
MAX_PIECES = 6
#: A crossing closer than this to the start of a piece is the crossing the piece started from.
_ROOT_EPS_S = 1e-13
_TWO_PI = 2.0 * math.pi


def _free_crossing_s(x: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """First time ``x + v t + a t^2 / 2`` reaches 0 from ``x <= 0`` (inf if never)."""
    disc = v * v - 2.0 * a * x
    root = np.sqrt(np.maximum(disc, 0.0))
    denom = v + root
    ok = (disc >= 0.0) & (denom > 0.0) & (x < 0.0)
    t = np.where(ok, 2.0 * (-x) / np.where(ok, denom, 1.0), np.inf)
    # Leaving the wall at x = 0 with v < 0: the parabola comes back only if pushed (a > 0).
    at_wall = (x == 0.0) & (v < 0.0) & (a > 0.0)
    return np.where(at_wall, -2.0 * v / np.where(at_wall, a, 1.0), t)


def _contact_crossing_s(amp: np.ndarray, phase: np.ndarray, x_eq: np.ndarray, w: np.ndarray) -> np.ndarray:
    """First time ``x_eq + amp cos(w t - phase)`` reaches 0 (inf if it never does)."""
    safe_amp = np.where(amp > 0.0, amp, 1.0)
    c = -x_eq / safe_amp
    reach = (amp > 0.0) & (c >= -1.0) & (c <= 1.0)
    alpha = np.arccos(np.clip(c, -1.0, 1.0))
    two_pi = 2.0 * np.pi
    th1 = np.mod(phase + alpha, two_pi)
    th2 = np.mod(phase - alpha, two_pi)
    # A root at t = 0 is where the piece started (the wall it just crossed): take the next one.
    th1 = np.where(th1 < _ROOT_EPS_S * w, two_pi, th1)
    th2 = np.where(th2 < _ROOT_EPS_S * w, two_pi, th2)
    return np.where(reach, np.minimum(th1, th2) / w, np.inf)


def _angle_hit(theta: np.ndarray, span: np.ndarray) -> np.ndarray:
    """True where the oscillator angle ``w t - phase`` passes ``theta (mod 2 pi)`` for t in [0, span / w]."""
    return np.mod(theta, 2.0 * np.pi) <= span


def step_contact(
    x_m: np.ndarray,
    v_m_s: np.ndarray,
    tau_n: np.ndarray,
    dt_s: float,
    m_kg: float,
    k_n_per_m: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Advance the contact model by ``dt_s`` with ``tau_n`` held.

    Returns ``(x_m, v_m_s, x_max_m, x_min_m)``: the state at the end of the step and the extreme penetration
    reached during it (so ``k max(x_max, 0)`` is the peak force in the step and ``x_min < 0`` means contact
    was lost at some instant of it).
    """
    x, v, tau = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x_m, v_m_s, tau_n)))
    x, v, tau = x.copy(), v.copy(), tau.copy()
    k = np.broadcast_to(np.asarray(k_n_per_m, dtype=float), x.shape)
    w = np.sqrt(k / m_kg)
    a_free = tau / m_kg
    x_eq = tau / k
    x_hi = x.copy()
    x_lo = x.copy()
    left = np.full(x.shape, float(dt_s))
    for piece in range(MAX_PIECES + 1):
        busy = left > 0.0
        if not busy.any():
            break
        last = piece == MAX_PIECES
        contact = (x > 0.0) | ((x == 0.0) & ((v > 0.0) | ((v == 0.0) & (tau > 0.0))))
        # Contact piece: x = x_eq + R cos(w t - phase).
        amp_a = x - x_eq
        amp_b = v / w
        amp = np.hypot(amp_a, amp_b)
        phase = np.arctan2(amp_b, amp_a)
        t_c = _contact_crossing_s(amp, phase, x_eq, w)
        # Free piece: parabola.
        t_f = _free_crossing_s(x, v, a_free)
        t_cross = np.where(contact, t_c, t_f)
        crosses = (t_cross < left) & busy & (not last)
        t = np.where(busy, np.where(crosses, t_cross, left), 0.0)

        wt = w * t
        xc = x_eq + amp_a * np.cos(wt) + amp_b * np.sin(wt)
        vc = w * (-amp_a * np.sin(wt) + amp_b * np.cos(wt))
        xf = x + v * t + 0.5 * a_free * t * t
        vf = v + a_free * t
        # Extremes inside the piece: the oscillator crest/trough, or the parabola's vertex.
        span = wt
        hi_c = np.where(_angle_hit(phase, span), x_eq + amp, np.maximum(x, xc))
        lo_c = np.where(_angle_hit(phase + np.pi, span), x_eq - amp, np.minimum(x, xc))
        t_vertex = np.where(a_free != 0.0, -v / np.where(a_free != 0.0, a_free, 1.0), -1.0)
        in_piece = (t_vertex > 0.0) & (t_vertex < t)
        x_vertex = x + v * t_vertex + 0.5 * a_free * t_vertex * t_vertex
        hi_f = np.where(in_piece, np.maximum(x_vertex, np.maximum(x, xf)), np.maximum(x, xf))
        lo_f = np.where(in_piece, np.minimum(x_vertex, np.minimum(x, xf)), np.minimum(x, xf))

        x_new = np.where(contact, xc, xf)
        v_new = np.where(contact, vc, vf)
        x_hi = np.where(busy, np.maximum(x_hi, np.where(contact, hi_c, hi_f)), x_hi)
        x_lo = np.where(busy, np.minimum(x_lo, np.where(contact, lo_c, lo_f)), x_lo)
        # Land exactly on the wall at a crossing, moving the way the crossing goes.
        x_new = np.where(crosses, 0.0, x_new)
        v_new = np.where(crosses & contact, np.minimum(v_new, 0.0), v_new)
        v_new = np.where(crosses & ~contact, np.maximum(v_new, 0.0), v_new)
        x = np.where(busy, x_new, x)
        v = np.where(busy, v_new, v)
        left = np.where(busy, left - t, left)
        left = np.where(crosses, left, 0.0)
    return x, v, x_hi, x_lo


def step_contact_scalar(
    x_m: float, v_m_s: float, tau_n: float, dt_s: float, m_kg: float, k_n_per_m: float
) -> tuple[float, float, float, float]:
    """:func:`step_contact` for one plant, in plain floats (a single scenario run is 20x faster this way)."""
    w = math.sqrt(k_n_per_m / m_kg)
    a_free = tau_n / m_kg
    x_eq = tau_n / k_n_per_m
    x, v = float(x_m), float(v_m_s)
    x_hi = x_lo = x
    left = float(dt_s)
    for piece in range(MAX_PIECES + 1):
        if left <= 0.0:
            break
        last = piece == MAX_PIECES
        if x > 0.0 or (x == 0.0 and (v > 0.0 or (v == 0.0 and tau_n > 0.0))):
            amp_a, amp_b = x - x_eq, v / w
            amp = math.hypot(amp_a, amp_b)
            phase = math.atan2(amp_b, amp_a)
            t_cross = math.inf
            if amp > 0.0 and -1.0 <= -x_eq / amp <= 1.0:
                alpha = math.acos(-x_eq / amp)
                ths = [(phase + alpha) % _TWO_PI, (phase - alpha) % _TWO_PI]
                t_cross = min(th if th >= _ROOT_EPS_S * w else _TWO_PI for th in ths) / w
            crosses = t_cross < left and not last
            t = t_cross if crosses else left
            wt = w * t
            x1 = x_eq + amp_a * math.cos(wt) + amp_b * math.sin(wt)
            v1 = w * (-amp_a * math.sin(wt) + amp_b * math.cos(wt))
            x_hi = max(x_hi, x1, x_eq + amp if phase % _TWO_PI <= wt else -math.inf)
            x_lo = min(x_lo, x1, x_eq - amp if (phase + math.pi) % _TWO_PI <= wt else math.inf)
            if crosses:
                x1, v1 = 0.0, min(v1, 0.0)
        else:
            t_cross = math.inf
            if x < 0.0:
                disc = v * v - 2.0 * a_free * x
                if disc >= 0.0 and v + math.sqrt(disc) > 0.0:
                    t_cross = 2.0 * (-x) / (v + math.sqrt(disc))
            elif v < 0.0 and a_free > 0.0:
                t_cross = -2.0 * v / a_free
            crosses = t_cross < left and not last
            t = t_cross if crosses else left
            x1 = x + v * t + 0.5 * a_free * t * t
            v1 = v + a_free * t
            x_hi, x_lo = max(x_hi, x1), min(x_lo, x1)
            if a_free != 0.0 and 0.0 < -v / a_free < t:
                tv = -v / a_free
                xv = x + v * tv + 0.5 * a_free * tv * tv
                x_hi, x_lo = max(x_hi, xv), min(x_lo, xv)
            if crosses:
                x1, v1 = 0.0, max(v1, 0.0)
        x, v = x1, v1
        left = left - t if crosses else 0.0
    return x, v, x_hi, x_lo
