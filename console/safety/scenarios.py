"""Headless runs of the report's two hybrid-control simulations (section 6.2.3), as JSON-ready dicts.

Both use the report's example: m = 1 kg, tau_m = 80 N, k = 1e4 N/m, [F_min, F_max] = [0.5, 50] N, and the
exact contact plant of :mod:`console.safety.contact_model`. The high-level command is computed once per
teleoperation sample (``dt_s``, 1 kHz) and held; the layer runs ``params.substeps`` times per sample on the
slave's own measurements (see :mod:`console.safety.hybrid`). With ``layer=False`` the command goes straight
to the actuator (which still saturates at ``tau_m``).

* :func:`run_approach` (fig. 6.2): free motion from 0.5 m at 5 m/s toward the wall. The command tracks the
  maximum approach speed (6.14 with F = 0) with a velocity loop, "so that contact is made as quickly as
  possible", and keeps pushing at that speed after contact (``command="track"``, the hardest case for
  ``F_max``); ``command="zero"`` drops the command at contact (the hardest case for ``F_min``: the rebound)
  and ``command="hold"`` regulates a contact force.
* :func:`run_contact_sine` (fig. 6.3): PD tracking of a sinusoidal position in contact. The report gives no
  numbers for the reference; ours swings the reference force ``k x_ref`` from -15 N to 65 N (2.5 mm +- 4 mm at
  1 Hz), so the PD runs into both bounds every cycle, as in the figure. The chattering is counted as
  switches between the law's regimes (free, braking at the upper bound, pushing at the lower one).

Time series are included only with ``series=True`` (one row per teleoperation sample).

References: Cavusoglu 1997, section 6.2.3, figs. 6.2-6.3.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from console.safety.boundary import approach_speed_m_s
from console.safety.contact_model import step_contact_scalar
from console.safety.hybrid import SafetyParams, SafetyState, step

#: Velocity-loop gain of the approach command: settles in ~5 ms, and its small error at the approach speed
#: is what the report calls "tracking a constant velocity requires negligible force".
APPROACH_GAIN_N_S_PER_M = 200.0
#: Commands of the approach run after contact.
APPROACH_COMMANDS = ("track", "zero", "hold")


def _simulate(
    p: SafetyParams,
    k_n_per_m: float,
    x0_m: float,
    v0_m_s: float,
    command: Callable[[float, float, float, float], float],
    duration_s: float,
    dt_s: float,
    layer: bool,
    noise_force_n: float,
    noise_velocity_m_s: float,
    seed: int,
    series: bool,
) -> dict:
    """Run plant, command (every ``dt_s``) and layer (every ``dt_s / substeps``); collect metrics."""
    rng = np.random.default_rng(seed)
    sub = p.substeps
    h = dt_s / sub
    tm = p.tau_max_n
    n = round(duration_s / dt_s)
    x, v = float(x0_m), float(v0_m_s)
    state = SafetyState.initial()
    peak = max(k_n_per_m * x, 0.0)
    contact_speed = None
    contact_time = None
    latched = False
    least_after = np.inf
    lost = False
    episodes = 0
    samples_on = 0
    switches = 0
    prev_on = False
    prev_regime = 0
    rows: dict[str, list] = {k: [] for k in ("t_s", "x_m", "v_m_s", "force_n", "peak_force_n", "tau_cmd_n")}
    rows.update(tau_applied_n=[], intervened=[])
    for i in range(n):
        f_meas = k_n_per_m * max(x, 0.0) + noise_force_n * rng.standard_normal()
        v_meas = v + noise_velocity_m_s * rng.standard_normal()
        cmd = float(command(i * dt_s, x, v_meas, max(f_meas, 0.0)))
        row_peak, row_tau, row_on = 0.0, 0.0, False
        if series:
            rows["t_s"].append(i * dt_s)
            rows["x_m"].append(x)
            rows["v_m_s"].append(v)
            rows["force_n"].append(k_n_per_m * max(x, 0.0))
            rows["tau_cmd_n"].append(cmd)
        for j in range(sub):
            if j:
                f_meas = k_n_per_m * max(x, 0.0) + noise_force_n * rng.standard_normal()
                v_meas = v + noise_velocity_m_s * rng.standard_normal()
            if layer:
                tau_a, state, on_a = step(p, state, v_meas, f_meas, cmd, h)
                tau, on = float(tau_a), bool(on_a)
            else:
                tau, on = float(np.clip(cmd, -tm, tm)), False
            was_latched = latched
            latched = latched or f_meas >= p.f_min_n
            x1, v1, x_hi, x_lo = (float(a) for a in step_contact_scalar(x, v, tau, h, p.m_kg, k_n_per_m))
            if contact_speed is None and x < 0.0 < x_hi:
                # Touch-down speed of the free parabola: v^2 - 2 a x at x = 0.
                contact_speed = float(np.sqrt(max(v * v - 2.0 * (tau / p.m_kg) * min(x, 0.0), 0.0)))
                contact_time = (i * sub + j) * h
            peak = max(peak, k_n_per_m * max(x_hi, 0.0))
            if was_latched:
                least_after = min(least_after, k_n_per_m * max(x_lo, 0.0))
                lost = lost or x_lo < 0.0
            regime = 0 if not on else (1 if tau < np.clip(cmd, -tm, tm) else -1)
            switches += regime != prev_regime
            episodes += on and not prev_on
            samples_on += on
            prev_on, prev_regime = on, regime
            row_peak = max(row_peak, k_n_per_m * max(x_hi, 0.0))
            row_tau += tau / sub
            row_on = row_on or on
            x, v = x1, v1
        if series:
            rows["peak_force_n"].append(row_peak)
            rows["tau_applied_n"].append(row_tau)
            rows["intervened"].append(row_on)
    out = {
        "peak_force_n": peak,
        "contact_speed_m_s": contact_speed,
        "contact_time_s": contact_time,
        "contact_lost": bool(lost),
        "min_force_after_contact_n": float(least_after) if latched else None,
        "final_force_n": k_n_per_m * max(x, 0.0),
        "safety_interventions": int(episodes),
        "intervention_fraction": samples_on / (n * sub),
        "switches_per_s": switches / duration_s,
        "force_within_bounds": bool(
            peak <= p.f_max_n * 1.01 and (not latched or least_after >= p.f_min_n * 0.99)
        ),
        "layer": bool(layer),
        "params": {**asdict(p), "k_n_per_m": k_n_per_m, "dt_s": dt_s, "local_dt_s": h},
    }
    if series:
        out["series"] = rows
    return out


def run_approach(
    params: SafetyParams | None = None,
    *,
    k_n_per_m: float = 1e4,
    distance_m: float = 0.5,
    speed_m_s: float = 5.0,
    command: str = "track",
    hold_force_n: float = 20.0,
    duration_s: float = 0.6,
    dt_s: float = 1e-3,
    layer: bool = True,
    noise_force_n: float = 0.0,
    noise_velocity_m_s: float = 0.0,
    seed: int = 0,
    series: bool = False,
) -> dict:
    """Approach and contact (fig. 6.2): expected touch-down near 1.02 m/s, peak <= F_max, no bounce."""
    p = SafetyParams() if params is None else params
    if command not in APPROACH_COMMANDS:
        raise ValueError(f"command must be one of {APPROACH_COMMANDS}, got {command!r}")
    v_target = approach_speed_m_s(p)
    b = APPROACH_GAIN_N_S_PER_M
    # Critical damping of the contact mode for the force-hold command.
    b_hold = 2.0 * np.sqrt(k_n_per_m * p.m_kg)
    seen = {"contact": False}

    def approach(t, x, v, f):
        seen["contact"] = seen["contact"] or f >= p.f_min_n
        if not seen["contact"] or command == "track":
            return b * (v_target - v)
        return 0.0 if command == "zero" else hold_force_n - b_hold * v

    out = _simulate(
        p,
        k_n_per_m,
        -distance_m,
        speed_m_s,
        approach,
        duration_s,
        dt_s,
        layer,
        noise_force_n,
        noise_velocity_m_s,
        seed,
        series,
    )
    out.update(task="approach", command=command, approach_speed_bound_m_s=v_target)
    return out


def run_contact_sine(
    params: SafetyParams | None = None,
    *,
    k_n_per_m: float = 1e4,
    offset_m: float = 2.5e-3,
    amplitude_m: float = 4e-3,
    frequency_hz: float = 1.0,
    kp_n_per_m: float = 5e4,
    kd_n_s_per_m: float = 500.0,
    duration_s: float = 2.0,
    dt_s: float = 1e-3,
    layer: bool = True,
    noise_force_n: float = 0.0,
    noise_velocity_m_s: float = 0.0,
    seed: int = 0,
    series: bool = False,
) -> dict:
    """In-contact sinusoid tracking with a PD (fig. 6.3): force held in [F_min, F_max], chattering counted."""
    p = SafetyParams() if params is None else params
    w = 2.0 * np.pi * frequency_hz
    err_sq = []

    def pd(t, x, v, f):
        x_ref = offset_m + amplitude_m * np.sin(w * t)
        v_ref = amplitude_m * w * np.cos(w * t)
        err_sq.append((x_ref - x) ** 2)
        return kp_n_per_m * (x_ref - x) + kd_n_s_per_m * (v_ref - v)

    # Start at rest on the reference's mean, in contact: the layer enters its contact phase at once.
    out = _simulate(
        p,
        k_n_per_m,
        offset_m,
        0.0,
        pd,
        duration_s,
        dt_s,
        layer,
        noise_force_n,
        noise_velocity_m_s,
        seed,
        series,
    )
    # Starting in contact, a touch-down speed means nothing here.
    del out["contact_speed_m_s"], out["contact_time_s"]
    out.update(
        task="contact-sine",
        tracking_rms_m=float(np.sqrt(np.mean(err_sq))),
        reference_force_range_n=[k_n_per_m * (offset_m - amplitude_m), k_n_per_m * (offset_m + amplitude_m)],
    )
    return out
