"""Exact stability of the sampled 1-DOF loop under delay: the simulator's own sample, linearized in contact,
analysed in the z-domain.

The continuous two-port analysis (:mod:`console.teleop.twoport`) answers for the loop as differential
equations; the simulator (:mod:`console.sim.onedof`) runs it at a sample time ``T``: devices integrated
exactly over each sample for held forces, each law stepped once per sample, the channel in whole samples.
Sampling changes the loop (a measurement waits a sample for the far side's action, every force is held, the
laws' difference forms are not their derivatives), so the continuous margin is only an approximation of the
sampled one. This module analyses what the simulator computes.

Each side is one sample of the simulator with the channel cut: the master's devices, hand and law (state
``s_m``: position, velocity, the last velocity for the acceleration estimate, the law's state) take the
backward message and give the forward one; the slave's devices, tissue (in contact) and law likewise. In
contact every piece is affine, so one central difference per state and message slot, evaluated by the same
functions the simulator calls (:func:`console.sim.onedof.device_coefficients`, :func:`~console.sim.onedof.
advance`, :func:`~console.sim.onedof.hand_force`, :func:`~console.sim.onedof.tissue_force` and the law's
``master_step`` / ``slave_step``), gives each side's state space exactly:

    s+ = A s + B r,   t = C s + D r       (r: the message received, t: the message sent)

Only the motion slots of a message are perturbed (position, velocity, acceleration, sensed force, actuator
force, wave); the energy slots are bookkeeping of the passivity layers, held so that no reservoir binds (the
linear regime of those laws). States that act on nothing (the energy counters) are dropped.

With one-way delays ``d_f`` and ``d_b`` samples, the forward message reaches the slave ``d_f`` samples after
it is sent and the backward one the master ``d_b + 1`` after, so with ``G_m(z)``, ``G_s(z)`` the sides'
transfer matrices the closed loop's characteristic function is ``det(I - G_m(z) G_s(z) z^-n)``, ``n = d_f +
d_b + 1``. Its roots outside the unit circle are counted by the argument principle on the circle: the open
loop's poles outside (the eigenvalues of ``A_m`` and ``A_s``) less the winding number of that determinant
around 0 (:func:`unstable_roots`). :func:`closed_loop_matrix` assembles the whole loop with its delay lines
for a direct eigenvalue check and the growth rate ``ln(rho) / T`` a simulation shows.

Limits: the tissue stays in contact (the analysis of a loop that bounces off is not linear), no jitter or
loss, no safety filter; laws without a linear model (the passivity controller) are not analysed.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numpy as np

from console.sim.onedof import OneDofPlant, advance, device_coefficients, hand_force, tissue_force
from console.teleop.controllers import get_controller, validate_gains
from console.teleop.messages import MSG_LEN, PORT_E, TAG, WAVE_E, Local

#: Message slots that carry motion (perturbed); the energy slots are held, the tag is the writer's.
MOTION_SLOTS = tuple(i for i in range(MSG_LEN) if i not in (WAVE_E, PORT_E, TAG))
#: Energy slots of a received message in the linearization: a full reservoir, so no wave is scaled down.
_FULL_RESERVOIR_J = 1e12
#: Size of the central differences: every piece is affine, so the size only sets the rounding.
_H = 1e-3
#: Radius of the counting contour: just outside the unit circle, so a root on the circle (a neutral mode,
#: growing at most ``ln(_RADIUS) / T``, 1e-4 /s at 1 kHz) counts as stable, not as undecidable.
_RADIUS = 1.0 + 1e-7
#: An open-loop eigenvalue this close to the contour makes the count undecidable.
_CIRCLE_TOL = 1e-9
#: The contour's points at most (base grid and refinement).
_MAX_POINTS = 1 << 20
#: A refined interval is cut into this many.
_SPLIT = 16


@dataclass(frozen=True)
class SideModel:
    """One side's sample with the channel cut: ``s+ = a s + b r + e u``, ``t = c s + d r + f u`` over the
    motion slots (:data:`MOTION_SLOTS`) of the received message ``r`` and the sent message ``t``; ``u`` is
    the side's outside input (the master's: the hand's drive about its intended path, N; the slave has
    none). ``names`` are the states kept: ``x``, ``v``, ``v_prev``, then the law's, ``law0``, ``law1``..."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    e: np.ndarray
    f: np.ndarray
    names: tuple[str, ...]

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.a) if self.a.size else np.zeros(0, dtype=complex)

    @functools.cached_property
    def _modes(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(poles, residues (out, n, in))`` of a well-conditioned eigenbasis of ``a``, else None."""
        if not self.a.size:
            return None
        poles, vecs = np.linalg.eig(self.a)
        if np.linalg.cond(vecs) > 1e8:
            return None
        return poles, (self.c @ vecs)[:, :, None] * np.linalg.solve(vecs, self.b)[None, :, :]

    def response(self, z: np.ndarray, rows=slice(None), cols=slice(None)) -> np.ndarray:
        """``G(z) = c (z I - a)^-1 b + d`` at each point of ``z``, its ``rows`` (sent slots) and ``cols``
        (received slots) only: ``(len(z), rows, cols)``; a sum of residues over ``z - pole``, or a solve
        where ``a`` has no well-conditioned eigenbasis."""
        d = self.d[rows][:, cols].astype(complex)
        if not self.a.size:
            return np.broadcast_to(d, (len(z), *d.shape)).copy()
        if self._modes is not None:
            poles, residues = self._modes
            r = residues[rows][:, :, cols]  # (out, n, in)
            flat = (1.0 / (z[:, None] - poles)) @ r.transpose(1, 0, 2).reshape(len(poles), -1)
            return flat.reshape(len(z), *d.shape) + d
        m = z[:, None, None] * np.eye(self.a.shape[0]) - self.a
        b = np.broadcast_to(self.b[:, cols], (len(z), self.b.shape[0], d.shape[1]))
        return d + self.c[rows] @ np.linalg.solve(m, b)


def _flatten(state) -> list[np.ndarray]:
    if isinstance(state, tuple):
        return [leaf for item in state for leaf in _flatten(item)]
    return [state]


def _rebuild(template, leaves: list[np.ndarray]):
    """``template``'s tuple structure with its leaves taken in order from ``leaves`` (consumed)."""
    if isinstance(template, tuple):
        items = [_rebuild(item, leaves) for item in template]
        return type(template)(*items) if hasattr(template, "_fields") else tuple(items)
    return leaves.pop(0)


def _probe(step, names: tuple[str, ...], base: np.ndarray, n_ext: int) -> SideModel:
    """Central differences of ``step(states (P, n_state), received (P, MSG_LEN), outside (P, n_ext)) ->
    (states+, sent)`` about ``base`` (the state's base point; the message's is zero motion and a full
    reservoir, the outside input's zero)."""
    n_state, n_in = len(names), len(MOTION_SLOTS)
    n = n_state + n_in + n_ext
    delta = np.concatenate([np.eye(n), -np.eye(n)]) * _H
    states = base + delta[:, :n_state]
    received = np.zeros((2 * n, MSG_LEN))
    received[:, list(MOTION_SLOTS)] = delta[:, n_state : n_state + n_in]
    received[:, [WAVE_E, PORT_E]] = _FULL_RESERVOIR_J
    new, sent = step(states, received, delta[:, n_state + n_in :])
    out = np.concatenate([new, sent[:, list(MOTION_SLOTS)]], axis=1)
    jac = ((out[:n] - out[n:]) / (2 * _H)).T  # (n_state + n_out, n_state + n_in + n_ext)
    ins, ext = slice(n_state, n_state + n_in), slice(n_state + n_in, n)
    top, bottom = jac[:n_state], jac[n_state:]
    return SideModel(top[:, :n_state], top[:, ins], bottom[:, :n_state], bottom[:, ins], top[:, ext],
                     bottom[:, ext], names)  # fmt: skip


def _reduced(m: SideModel) -> SideModel:
    """``m`` without the states that act on no other state and no output (the energy counters)."""
    keep = np.ones(m.a.shape[0], dtype=bool)
    while True:
        a, c = m.a[np.ix_(keep, keep)], m.c[:, keep]
        silent = ~(np.any(a - np.diag(np.diag(a)), axis=0) | np.any(c, axis=0))
        if not silent.any():
            names = tuple(n for n, k in zip(m.names, keep, strict=True) if k)
            return SideModel(a, m.b[keep], c, m.d, m.e[keep], m.f, names)
        keep[np.flatnonzero(keep)[silent]] = False


def side_models(controller: str, gains: dict | None, k_env_n_per_m: float, plant: OneDofPlant | None = None,
                dt_s: float = 1e-3) -> tuple[SideModel, SideModel]:  # fmt: skip
    """``(master, slave)``: the two sides of the simulator's sample, linearized with the slave in contact with
    tissue of stiffness ``k_env_n_per_m`` (the plant's other fields as given)."""
    if not float(k_env_n_per_m) > 0:
        raise ValueError(f"in contact only: tissue stiffness must be > 0 N/m, not {k_env_n_per_m!r}")
    ctrl = get_controller(controller)
    g = validate_gains(ctrl.name, gains)
    base_plant = plant or OneDofPlant()
    p = {f.name: np.asarray(getattr(base_plant, f.name), float) for f in fields(base_plant)}
    p["k_env_n_per_m"] = np.asarray(float(k_env_n_per_m))
    cm, _, cs_cont = device_coefficients(p, dt_s)
    zero = np.zeros((1, 1))
    tag = np.full((1, 1), ctrl.tag)
    msg0 = np.concatenate([np.zeros((1, 1, MSG_LEN - 1)), tag[..., None]], axis=-1)
    loc0 = Local(zero, zero, zero, zero)
    templates = (ctrl.master_init(g, loc0, msg0), ctrl.slave_init(g, loc0, msg0))

    def side(master: bool):
        template = templates[0 if master else 1]
        n_law = len(_flatten(template))
        # The slave rests inside the tissue, deep enough that no perturbation leaves it.
        depth = 4 * _H * (1.0 + float(p["b_env_n_s_per_m"]) / max(float(k_env_n_per_m), 1e-300))
        x0 = 0.0 if master else float(p["x_wall_m"]) + depth

        def step(states: np.ndarray, received: np.ndarray, outside: np.ndarray):
            col = [states[:, i : i + 1] for i in range(states.shape[1])]
            x, v, v_prev = col[:3]
            law = _rebuild(template, col[3:])
            msg = received[:, None, :].copy()
            msg[..., TAG] = ctrl.tag
            a = (v - v_prev) / dt_s if ctrl.needs_acceleration else np.zeros_like(x)
            if master:
                u_h = outside[:, :1]
                f = hand_force(u_h, x, v, a, p) if ctrl.needs_hand_force else np.zeros_like(x)
                force, sent, law = ctrl.master_step(g, law, Local(x, v, a, f), msg, dt_s)
                x_new, v_new = advance(cm, x, v, u_h - force)
            else:
                f, contact = tissue_force(x, v, p)
                if not contact.all():  # the probe's depth keeps every perturbation inside the tissue
                    raise RuntimeError("the linearization left the tissue")
                force, sent, law = ctrl.slave_step(g, law, Local(x, v, a, f), msg, dt_s)
                x_new, v_new = advance(cs_cont, x, v, force + p["k_env_n_per_m"] * p["x_wall_m"])
            leaves = [np.broadcast_to(leaf, x.shape) for leaf in _flatten(law)]
            new = np.concatenate([x_new, v_new, v, *leaves], axis=1)
            return new, sent[:, 0, :]

        names = ("x", "v", "v_prev", *(f"law{i}" for i in range(n_law)))
        base = np.zeros(len(names))
        base[0] = x0
        return _reduced(_probe(step, names, base, 1 if master else 0))

    return side(True), side(False)


def _reads(side: SideModel) -> np.ndarray:
    """Indices into :data:`MOTION_SLOTS` of the received slots ``side`` acts on."""
    return np.flatnonzero(np.any(side.b, axis=0) | np.any(side.d, axis=0))


def _loop(master: SideModel, slave: SideModel):
    """``lam(z) -> (len(z), r)``: the eigenvalues of the loop's transfer ``G_s G_m`` over the ``r`` slots the
    master reads (``det(I - w G_m G_s) = det(I - w G_s G_m)``, the smaller of the two)."""
    reads = _reads(master)

    def lam(z: np.ndarray) -> np.ndarray:
        if not reads.size:
            return np.zeros((len(z), 0), dtype=complex)
        loop = slave.response(z, rows=reads) @ master.response(z, cols=reads)
        if reads.size == 1:
            return loop[:, 0, :]
        if reads.size == 2:  # the roots of l^2 - tr l + det, without a general eigensolver per point
            tr = loop[:, 0, 0] + loop[:, 1, 1]
            root = np.sqrt(tr * tr - 4.0 * (loop[:, 0, 0] * loop[:, 1, 1] - loop[:, 0, 1] * loop[:, 1, 0]))
            return np.stack([(tr + root) / 2, (tr - root) / 2], axis=1)
        return np.linalg.eigvals(loop)

    return lam


def _winding(lam, theta: np.ndarray, lam_grid: np.ndarray, n: int) -> float | None:
    """Winding number about 0 of ``det(I - G_m G_s z^-n)`` along the contour ``z = r e^(j theta)``, the grid
    refined where the phase turns by more than an eighth of a turn between points; None when it cannot be
    followed (a root on the contour)."""

    def det(th: np.ndarray, lm: np.ndarray) -> np.ndarray:
        w = np.exp(-1j * n * th) / _RADIUS**n
        return np.prod(1.0 - lm * w[:, None], axis=1)

    f = det(theta, lam_grid)
    for _ in range(30):
        if not np.all(np.isfinite(f)) or np.any(f == 0):
            return None
        step = np.angle(f[1:] / f[:-1])
        bad = np.flatnonzero(np.abs(step) > np.pi / 4)
        if not bad.size:
            return float(np.sum(step) / (2 * np.pi))
        if theta.size + bad.size * (_SPLIT - 1) > _MAX_POINTS:
            return None
        # Each bad interval gets _SPLIT - 1 points inside it: a root near the contour needs a few rounds only.
        frac = np.arange(1, _SPLIT) / _SPLIT
        mid = (theta[bad, None] + (theta[bad + 1] - theta[bad])[:, None] * frac).ravel()
        fm = det(mid, lam(_RADIUS * np.exp(1j * mid)))
        at = np.repeat(bad + 1, _SPLIT - 1)
        theta = np.insert(theta, at, mid)
        f = np.insert(f, at, fm)
    return None


def unstable_roots(
    master: SideModel, slave: SideModel, round_trip_samples, *, min_points: int = 1024
) -> np.ndarray:
    """Closed-loop roots outside the unit circle for each round trip ``n = d_f + d_b + 1`` (samples) of
    ``round_trip_samples``; -1 where the count is undecidable (an open-loop pole on the contour, a root on
    it). The contour runs just outside the unit circle (:data:`_RADIUS`), so a root on the circle itself (the
    wave controller's position drift, a neutral offset that never grows) counts as stable."""
    ns = np.atleast_1d(np.asarray(round_trip_samples, dtype=int))
    out = np.full(ns.shape, -1)
    poles = np.concatenate([master.poles, slave.poles])
    gap = np.abs(np.abs(poles) - _RADIUS)
    if np.any(gap < _CIRCLE_TOL):
        return out
    open_out = int(np.sum(np.abs(poles) > _RADIUS))
    # The base grid resolves the delay's turns and the open loop's sharpest resonance; refinement does the
    # rest. One grid of 2^m points serves every delay, each taking every stride-th point of it.
    sharpest = float(np.min(gap, initial=1.0))

    def size(n: int) -> int:
        want = min(_MAX_POINTS // 4, max(min_points, 16 * n, 4 * np.pi / sharpest))
        return 1 << int(np.ceil(np.log2(want)))

    points = size(int(ns.max(initial=1)))
    theta = np.linspace(0.0, 2 * np.pi, points + 1)
    lam = _loop(master, slave)
    lam_grid = lam(_RADIUS * np.exp(1j * theta))
    for i, n in enumerate(ns):
        stride = points // size(int(n))
        winding = _winding(lam, theta[::stride], lam_grid[::stride], int(n))
        if winding is None:
            continue
        count = open_out - winding
        if abs(count - round(count)) < 1e-6 and round(count) >= 0:
            out[i] = round(count)
    return out


def line_slots(master: SideModel, slave: SideModel) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The message slots (:mod:`console.teleop.messages` indices) each delay line of :func:`closed_loop`
    carries: ``(forward, backward)``, the slots the slave and the master read (the others reach nothing)."""
    return (tuple(MOTION_SLOTS[i] for i in _reads(slave)), tuple(MOTION_SLOTS[i] for i in _reads(master)))


def closed_loop(
    master: SideModel, slave: SideModel, delay_fwd: int, delay_bwd: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the whole sampled loop, ``z+ = A z + B u``: both sides and the channel's delay lines
    (``d_f`` samples of forward messages, ``d_b + 1`` of backward ones, oldest first, each holding the slots
    of :func:`line_slots`), ``u`` the master's outside input. The state's layout: :func:`state_slices`. Its
    size grows with the delays; it serves direct eigenvalue checks of :func:`unstable_roots`, the growth rate
    ``ln(rho) / T``, and simulation of the linear loop (``scipy.signal.dlsim``)."""
    nm, ns_ = master.a.shape[0], slave.a.shape[0]
    reads_s, reads_m = _reads(slave), _reads(master)
    pf, pb = len(reads_s), len(reads_m)
    lf, lb = int(delay_fwd), int(delay_bwd) + 1
    size = nm + ns_ + pf * lf + pb * lb
    ne = master.e.shape[1]
    of, ob = nm + ns_, nm + ns_ + pf * lf

    def pick(start: int, n: int) -> np.ndarray:  # rows reading ``n`` entries of [z, u] from ``start``
        m = np.zeros((n, size + ne))
        m[:, start : start + n] = np.eye(n)
        return m

    s_m, s_s, u = pick(0, nm), pick(nm, ns_), pick(size, ne)
    r_b = pick(ob, pb)  # what the master reads now: the backward line's oldest
    t_f = (master.c @ s_m + master.d[:, reads_m] @ r_b + master.f @ u)[reads_s]
    r_f = pick(of, pf) if lf else t_f  # the forward message reaching the slave now
    t_b = (slave.c @ s_s + slave.d[:, reads_s] @ r_f)[reads_m]
    rows = np.zeros((size, size + ne))
    rows[:nm] = master.a @ s_m + master.b[:, reads_m] @ r_b + master.e @ u
    rows[nm:of] = slave.a @ s_s + slave.b[:, reads_s] @ r_f
    for line, width, length, newest in ((of, pf, lf, t_f), (ob, pb, lb, t_b)):  # shift; the newest last
        for j in range(length):
            taken = pick(line + width * (j + 1), width) if j + 1 < length else newest
            rows[line + width * j : line + width * (j + 1)] = taken
    return rows[:, :size], rows[:, size:]


def closed_loop_matrix(master: SideModel, slave: SideModel, delay_fwd: int, delay_bwd: int) -> np.ndarray:
    """The state matrix ``A`` of :func:`closed_loop`."""
    return closed_loop(master, slave, delay_fwd, delay_bwd)[0]


def state_slices(master: SideModel, slave: SideModel, delay_fwd: int) -> dict[str, slice]:
    """Where each part of :func:`closed_loop`'s state sits: ``master``, ``slave`` (their :attr:`SideModel.
    names`), ``forward`` and ``backward`` (the lines' messages, oldest first, each the slots of
    :func:`line_slots`)."""
    nm, ns_ = master.a.shape[0], slave.a.shape[0]
    of = nm + ns_
    ob = of + len(_reads(slave)) * int(delay_fwd)
    return {"master": slice(0, nm), "slave": slice(nm, of), "forward": slice(of, ob),
            "backward": slice(ob, None)}  # fmt: skip


def stable(controller: str, gains: dict | None, k_env_n_per_m: float, round_trip_samples,
           plant: OneDofPlant | None = None, dt_s: float = 1e-3) -> np.ndarray:  # fmt: skip
    """1 where the sampled loop in contact is stable at each round trip (samples, ``d_f + d_b + 1``), 0 where
    it is not, -1 where the count is undecidable (:func:`unstable_roots`) or the law has no linear model."""
    if get_controller(controller).linear_model is None:
        return np.full(np.shape(np.atleast_1d(round_trip_samples)), -1, dtype=np.int8)
    master, slave = side_models(controller, gains, k_env_n_per_m, plant, dt_s)
    roots = unstable_roots(master, slave, round_trip_samples)
    return np.where(roots < 0, -1, roots == 0).astype(np.int8)
