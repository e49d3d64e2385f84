"""Batched 1-DOF master-slave simulation under delay: the report's chapter 5 test bench.

Model (sign convention of :mod:`console.teleop.controllers._base`; ``x_m`` and ``x_s`` point the same way):

    master   M_m x_m'' + B_m x_m' = F_h - F_m
    slave    M_s x_s'' + B_s x_s' = F_s - F_e
    operator F_h = F_h* - Z_h x_m'       with Z_h = M_h s + B_h + K_h / s about the intended path x_d(t):
             F_h = f_d(t) + K_h (x_d - x_m) + B_h (x_d' - x_m') - M_h x_m''
    tissue   F_e = max(k (x_s - x_w) + b_e x_s', 0)  while x_s > x_w   (report eq. 6.4, with damping)

Both devices are integrated exactly over each sample for forces held constant over it (zero-order hold, the
way a 1 kHz controller drives its amplifiers): the hand's spring and damper belong to the master's
continuous dynamics, the tissue's to the slave's while in contact (the contact state is taken at the start of
the sample). Between crossings of the tissue surface the flow is exact and adds no numerical energy. A
crossing inside a sample is seen at the next sample's start, so each one at speed ``v`` adds or removes at
most the spring's ``K (v T)^2 / 2`` and the damper's ``b_e v^2 T``: a fraction ``(K T^2 + 2 b_e T) / m_s``
of the slave's kinetic energy there (1 % at 1e4 N/m with 1 kg at 1 kHz and no damping; at 1e6 N/m, where a
contact lasts about three samples, the bound is 100 % and a bounce loses up to 70 %; a test checks the exit
crossing).
Instability seen on tissue well below ``m_s / T^2`` belongs to the controller, the delay and the sampling.
Whether the master can render the stiffness it feels passively at the sample rate (Colgate, ``b > K T / 2``)
is reported by the sweeps (:func:`console.sim.sweep.passive_rendering`) and the live state (``rendering``).

Sample ``k``: the master reads the backward channel, acts, and sends; the forward channel delivers; the slave
reads its measurements, acts, and sends; an optional safety filter shapes the slave force; both devices
advance to ``k + 1``. What the slave sends at ``k`` is read by the master at ``k + 1`` at the earliest, so the
round trip is ``delay_fwd + delay_bwd + 1`` samples.

Everything is a numpy array of shape ``(*batch, n_axes)``: one call simulates a whole sweep (different
stiffness, delays, gains per item), a Python loop runs over time only. Recorded arrays have time on axis 0:
``(n_records, *batch, n_axes)``.

Safety hook: ``safety(x_s, v_s, f_e, f_cmd, dt) -> f_applied``, all ``(*batch, n_axes)`` arrays in SI units,
called once per sample, in order, right before the slave actuator and after the channel (no delay). It may
be a plain function or an object keeping its own state between calls; it must not modify its inputs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from console.plant.tissue import spring_batch
from console.teleop import channel as chan
from console.teleop import metrics as met
from console.teleop import switching
from console.teleop.controllers import Controller, get_controller, validate_gains
from console.teleop.messages import Local, initial_message

Safety = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class OneDofPlant:
    """Devices, operator hand and tissue; every field a scalar or an array broadcasting to the batch."""

    m_master_kg: float | np.ndarray = 0.5
    b_master_n_s_per_m: float | np.ndarray = 2.0
    m_slave_kg: float | np.ndarray = 1.0
    b_slave_n_s_per_m: float | np.ndarray = 5.0
    m_hand_kg: float | np.ndarray = 0.5
    b_hand_n_s_per_m: float | np.ndarray = 8.0
    k_hand_n_per_m: float | np.ndarray = 300.0
    k_env_n_per_m: float | np.ndarray = 1000.0
    b_env_n_s_per_m: float | np.ndarray = 0.0
    x_wall_m: float | np.ndarray = 0.05


@dataclass(frozen=True)
class OneDofResult:
    """Recorded trajectories ``(n_records, *batch, n_axes)`` (time on axis 0) and task metrics."""

    t_s: np.ndarray
    x_m: np.ndarray
    x_s: np.ndarray
    v_m: np.ndarray
    v_s: np.ndarray
    f_h: np.ndarray
    f_m: np.ndarray
    f_e: np.ndarray
    f_s: np.ndarray
    energy_j: np.ndarray  # energy absorbed by controller + channel, sum F_m dx_m - F_s dx_s
    metrics: dict


def delay_margin_ms(controller: str, gains: dict | None, k_env_n_per_m: float, omega_rad_s,
                    plant: OneDofPlant | None = None) -> float:  # fmt: skip
    """The round trip (ms) at which the linear model of this loop first loses stability: the two-port's
    exact crossing (:func:`console.teleop.twoport.loop_delay_margin_s`) with the plant's devices, its hand on
    the master and its tissue as the environment, on the frequency grid ``omega_rad_s``. inf: no delay
    destabilizes it; NaN: unstable without delay. The maps' analysis and the live oscillation warning."""
    from console.teleop import twoport

    p = plant or OneDofPlant()
    devices = twoport.Devices(p.m_master_kg, p.b_master_n_s_per_m, p.m_slave_kg, p.b_slave_n_s_per_m)
    hand = twoport.impedance(omega_rad_s, p.m_hand_kg, p.b_hand_n_s_per_m, p.k_hand_n_per_m)
    tissue = twoport.impedance(omega_rad_s, 0.0, p.b_env_n_s_per_m, k_env_n_per_m)
    margin_s = twoport.loop_delay_margin_s(controller, gains, hand, tissue, omega_rad_s, devices=devices)
    return float(margin_s) * 1e3


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack ``(N, n, n)``: scaling and squaring with a 14-term Taylor series.

    The scaling is chosen per matrix and the squarings are masked per matrix, so an item's result depends on
    that item alone (a sweep item equals the same configuration run alone, bit for bit).
    """
    norm = np.max(np.sum(np.abs(a), axis=-1), axis=-1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.25))).astype(int)
    x = a / (2.0**s)[:, None, None]
    eye = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
    term, e = eye.copy(), eye.copy()
    for j in range(1, 15):  # |x| <= 1/4: the remainder is below 1e-20
        term = term @ x / j
        e = e + term
    for j in range(int(s.max(initial=0))):
        e = np.where((j < s)[:, None, None], e @ e, e)
    return e


def zoh_coefficients(m, b, k, dt: float) -> tuple[np.ndarray, ...]:
    """Exact sampled model of ``m x'' + b x' + k x = u`` with ``u`` held over ``dt``.

    Returns ``(p11, p12, p21, p22, g1, g2)``, each shaped like the broadcast of the inputs, such that
    ``x+ = p11 x + p12 v + g1 u`` and ``v+ = p21 x + p22 v + g2 u`` (the exponential of the augmented
    matrix ``[[A, B], [0, 0]] dt``).
    """
    m, b, k = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (m, b, k)))
    n = m.size
    aug = np.zeros((n, 3, 3))
    aug[:, 0, 1] = 1.0
    aug[:, 1, 0] = -k.ravel() / m.ravel()
    aug[:, 1, 1] = -b.ravel() / m.ravel()
    aug[:, 1, 2] = 1.0 / m.ravel()
    e = _expm(aug * dt)
    picks = ((0, 0), (0, 1), (1, 0), (1, 1), (0, 2), (1, 2))
    return tuple(e[:, i, j].reshape(m.shape) for i, j in picks)


def device_coefficients(p: dict, dt: float) -> tuple[tuple[np.ndarray, ...], ...]:
    """``(master, slave_free, slave_contact)``: the exact sampled models (:func:`zoh_coefficients`) of the
    master with the hand's mass, spring and damper, of the slave in free flight, and of the slave with the
    tissue's spring and damper, from the plant's fields ``p`` (:class:`OneDofPlant` as a dict)."""
    mm = p["m_master_kg"] + p["m_hand_kg"]
    cm = zoh_coefficients(mm, p["b_master_n_s_per_m"] + p["b_hand_n_s_per_m"], p["k_hand_n_per_m"], dt)
    cs_free = zoh_coefficients(p["m_slave_kg"], p["b_slave_n_s_per_m"], 0.0, dt)
    cs_cont = zoh_coefficients(
        p["m_slave_kg"], p["b_slave_n_s_per_m"] + p["b_env_n_s_per_m"], p["k_env_n_per_m"], dt
    )
    return cm, cs_free, cs_cont


def advance(c, x, v, u) -> tuple[np.ndarray, np.ndarray]:
    """A device's position and velocity one sample on, its input ``u`` held (coefficients of
    :func:`zoh_coefficients`)."""
    return c[0] * x + c[1] * v + c[4] * u, c[2] * x + c[3] * v + c[5] * u


def hand_force(u_h, x_m, v_m, a_m, p: dict):
    """The hand's force on the master: its drive ``u_h`` (feed-forward, spring and damper about the intended
    path) less its spring, damper and mass at the master's motion."""
    return u_h - p["k_hand_n_per_m"] * x_m - p["b_hand_n_s_per_m"] * v_m - p["m_hand_kg"] * a_m


def tissue_force(x_s, v_s, p: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(F_e, in_contact)``: the tissue's force on the slave (eq. 6.4 with damping)."""
    f = spring_batch(x_s - p["x_wall_m"], v_s, p["k_env_n_per_m"], p["b_env_n_s_per_m"])
    return f, f > 0


def _series(a, n_steps: int, name: str) -> np.ndarray:
    """A scalar, or an array with time on axis 0, as an ``(n_steps, ...)`` array."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return np.full(n_steps, float(a))
    if a.shape[0] != n_steps:
        raise ValueError(f"{name} must have n_steps={n_steps} rows on axis 0, got shape {a.shape}")
    return a


def _shape(plant: OneDofPlant, gains: dict, arrays: Sequence[np.ndarray]) -> tuple[int, ...]:
    shapes = [np.shape(getattr(plant, f.name)) for f in fields(plant)]
    shapes += [np.shape(v) for v in gains.values()] + [np.shape(a) for a in arrays]
    shape = np.broadcast_shapes(*shapes)
    return shape if len(shape) else (1,)


def simulate(
    controller: str | Controller,
    gains: dict | None = None,
    plant: OneDofPlant | None = None,
    *,
    n_steps: int,
    dt_s: float = 1e-3,
    x_d: np.ndarray | None = None,
    f_d: np.ndarray | None = None,
    delay_fwd=0,
    delay_bwd=0,
    x0_m=0.0,
    x0_s=0.0,
    safety: Safety | None = None,
    switches: Sequence[tuple[int, str, dict | None]] = (),
    delay_changes: Sequence[tuple[int, object, object]] = (),
    capacity_samples: int | None = None,
    jitter_max_samples: int = 0,
    loss_prob: float = 0.0,
    max_skip: int = 1,
    rng: np.random.Generator | None = None,
    record_every: int = 1,
    force_limit_n: float = np.inf,
    transfer_tau_s: float = switching.TRANSFER_TAU_S,
) -> OneDofResult:
    """Run ``n_steps`` samples of the teleoperator.

    ``x_d``, ``f_d``: the operator's intended path (m) and feed-forward force (N), ``(n_steps, ...)``
    broadcasting to the batch (default: hold ``x0_m``, no force). ``delay_fwd``, ``delay_bwd``: samples,
    scalar or ``(*batch,)``. ``switches``: ``(step, controller_name, gains)`` to hand over at that step
    (bumpless, see :mod:`console.teleop.switching`); ``delay_changes``: ``(step, delay_fwd, delay_bwd)``.
    ``capacity_samples`` bounds later delay changes (default: the largest delay named anywhere); jitter,
    loss, ``max_skip`` and ``rng`` go to both channels (:func:`console.teleop.channel.make_channel`).
    ``force_limit_n``: threshold for the error count in the metrics. ``transfer_tau_s``: fade time of a
    switch's force offset.
    """
    ctrl = get_controller(controller) if isinstance(controller, str) else controller
    gains = validate_gains(ctrl.name, gains)
    plant = plant or OneDofPlant()
    if x_d is None:
        x_d = np.broadcast_to(np.asarray(x0_m, dtype=float), (n_steps, *np.shape(x0_m)))
    x_d = _series(x_d, n_steps, "x_d")
    f_d = _series(0.0 if f_d is None else f_d, n_steps, "f_d")
    dfwd, dbwd = np.asarray(delay_fwd), np.asarray(delay_bwd)
    shape = _shape(plant, gains, [x_d[0], f_d[0], dfwd[..., None], dbwd[..., None]])
    batch = shape[:-1]
    dt = float(dt_s)
    # Parameters keep their own (broadcastable) shapes: a scalar stays a scalar in the per-sample arithmetic,
    # which numpy does faster than an array broadcast against the batch.
    p = {f.name: np.asarray(getattr(plant, f.name), float) for f in fields(plant)}
    # Intended velocity by central differences: the operator's hand damper acts about it.
    v_d = np.gradient(x_d, dt, axis=0) if n_steps > 1 else np.zeros_like(x_d)
    # Time on axis 0, the rest aligned with the batch from the right (a (n_steps,) path drives every item).
    x_d, v_d, f_d = (
        a.reshape(n_steps, *(1,) * (len(shape) + 1 - a.ndim), *a.shape[1:]) for a in (x_d, v_d, f_d)
    )

    cm, cs_free, cs_cont = device_coefficients(p, dt)

    k_h, b_h = p["k_hand_n_per_m"], p["b_hand_n_s_per_m"]

    x_m = np.broadcast_to(np.asarray(x0_m, float), shape).copy()
    x_s = np.broadcast_to(np.asarray(x0_s, float), shape).copy()
    v_m, v_s = np.zeros(shape), np.zeros(shape)
    vm_prev, vs_prev = v_m, v_s
    zeros = np.zeros(shape)

    kx_w = p["k_env_n_per_m"] * p["x_wall_m"]

    f_e, contact = tissue_force(x_s, v_s, p)
    f_h = f_d[0] + k_h * (x_d[0] - x_m) + b_h * (v_d[0] - v_m)
    loc_m, loc_s = Local(x_m, v_m, zeros, f_h), Local(x_s, v_s, zeros, f_e)

    all_delays = [dfwd, dbwd] + [np.asarray(d) for _, a, b in delay_changes for d in (a, b)]
    cap = capacity_samples if capacity_samples is not None else int(max(np.max(d) for d in all_delays))
    kw = dict(
        capacity_samples=cap,
        jitter_max_samples=jitter_max_samples,
        loss_prob=loss_prob,
        max_skip=max_skip,
        rng=rng,
    )
    ch_f = chan.make_channel(initial_message(loc_m), np.broadcast_to(dfwd, batch), **kw)
    ch_b = chan.make_channel(initial_message(loc_s), np.broadcast_to(dbwd, batch), **kw)
    rx_b = initial_message(loc_s)
    rx_f = initial_message(loc_m)
    rt_m = switching.start(ctrl, gains, loc_m, rx_b, "master")
    rt_s = switching.start(ctrl, gains, loc_s, rx_f, "slave")
    switch_at = {int(k): (get_controller(name), g) for k, name, g in switches}
    delay_at = {int(k): (a, b) for k, a, b in delay_changes}
    # Hand force and accelerations are only computed every sample if some law in the run reads them.
    laws = [ctrl, *(c for c, _ in switch_at.values())]
    need_f_h = any(c.needs_hand_force for c in laws)
    need_acc = any(c.needs_acceleration for c in laws)

    n_rec = (n_steps + record_every - 1) // record_every
    rec = {name: np.empty((n_rec, *shape)) for name in ("x_m", "x_s", "v_m", "v_s", "f_h", "f_m", "f_e")}
    rec["f_s"] = np.empty((n_rec, *shape))
    rec["energy_j"] = np.empty((n_rec, *shape))
    energy = np.zeros(shape)
    plain = not switches
    inv_dt = 1.0 / dt
    m_step, s_step = ctrl.master_step, ctrl.slave_step
    sm, ss = rt_m.state, rt_s.state
    # The hand's drive about its intended path (spring, damper, feed-forward), a block of samples at once.
    per_sample = np.broadcast_shapes(k_h.shape, b_h.shape, x_d.shape[1:], f_d.shape[1:])
    chunk = max(1, min(n_steps, 2**22 // max(1, int(np.prod(per_sample)))))
    a_m = a_s = zeros
    f_h = zeros
    # Both contact modes stacked, so one np.where picks every slave coefficient when the contact changes; the
    # per-sample arithmetic then runs on contiguous rows of the result.
    both = np.broadcast_arrays(*cs_cont, *cs_free, zeros)
    cs_cont, cs_free = np.stack(both[:6]), np.stack(both[6:12])
    contact_c = contact
    c = np.where(contact, cs_cont, cs_free)

    for k in range(n_steps):
        j = k % chunk
        if j == 0:
            u_block = f_d[k : k + chunk] + k_h * x_d[k : k + chunk] + b_h * v_d[k : k + chunk]
        u_h = u_block[j]
        if k in delay_at:
            chan.set_delay(ch_f, np.broadcast_to(delay_at[k][0], batch))
            chan.set_delay(ch_b, np.broadcast_to(delay_at[k][1], batch))
        record = k % record_every == 0
        if need_acc or record:
            a_m, a_s = (v_m - vm_prev) * inv_dt, (v_s - vs_prev) * inv_dt
        if need_f_h or record:
            f_h = hand_force(u_h, x_m, v_m, a_m, p)
        loc_m = Local(x_m, v_m, a_m if need_acc else zeros, f_h if need_f_h else zeros)
        loc_s = Local(x_s, v_s, a_s if need_acc else zeros, f_e)
        if k in switch_at:
            new, g = switch_at[k]
            g = validate_gains(new.name, g)
            if plain:
                rt_m, rt_s = rt_m._replace(state=sm), rt_s._replace(state=ss)
                plain = False
            rt_m = switching.switch(rt_m, new, g, loc_m, rx_b, "master")
            rt_s = switching.switch(rt_s, new, g, loc_s, rx_f, "slave")
        if plain:
            f_m, tx_f, sm = m_step(gains, sm, loc_m, rx_b, dt)
        else:
            f_m, tx_f, rt_m = switching.master_step(rt_m, loc_m, rx_b, dt, transfer_tau_s)
        rx_f = chan.step(ch_f, tx_f)
        if plain:
            f_cmd, tx_b, ss = s_step(gains, ss, loc_s, rx_f, dt)
        else:
            f_cmd, tx_b, rt_s = switching.slave_step(rt_s, loc_s, rx_f, dt, transfer_tau_s)
        rx_b = chan.step(ch_b, tx_b)
        f_s = f_cmd if safety is None else safety(x_s, v_s, f_e, f_cmd, dt)

        if record:
            i = k // record_every
            rec["x_m"][i], rec["x_s"][i], rec["v_m"][i], rec["v_s"][i] = x_m, x_s, v_m, v_s
            rec["f_h"][i], rec["f_m"][i], rec["f_e"][i], rec["f_s"][i] = f_h, f_m, f_e, f_s
            rec["energy_j"][i] = energy

        # Master with the hand's spring and damper inside the held input.
        xm_new, vm_new = advance(cm, x_m, v_m, u_h - f_m)
        # Slave: free flight or the tissue's spring and damper, by the contact state at the sample start
        # (coefficients re-selected only when some item touches or leaves the tissue).
        if (contact != contact_c).any():
            c, contact_c = np.where(contact, cs_cont, cs_free), contact
        xs_new, vs_new = advance(c, x_s, v_s, f_s + kx_w * contact)

        energy = energy + f_m * (xm_new - x_m) - f_s * (xs_new - x_s)
        vm_prev, vs_prev = v_m, v_s
        x_m, v_m, x_s, v_s = xm_new, vm_new, xs_new, vs_new
        f_e, contact = tissue_force(x_s, v_s, p)

    return _result(rec, n_rec, record_every, dt, force_limit_n)


def _result(rec: dict, n_rec: int, record_every: int, dt: float, force_limit_n: float) -> OneDofResult:
    t = np.arange(n_rec) * (record_every * dt)
    metrics = met.task_metrics(
        t,
        rec["f_e"],
        position_error=rec["x_m"] - rec["x_s"],
        force_error=rec["f_m"] - rec["f_e"],
        energy=rec["energy_j"],
        force_limit_n=force_limit_n,
        dt_s=record_every * dt,
    )
    return OneDofResult(t_s=t, metrics=metrics, **rec)
