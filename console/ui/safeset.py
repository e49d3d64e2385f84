"""The report's velocity-force safe set (ch. 6) as two curves over the contact force, for the phase plot.

The boundary is the safety layer's (``safe_set_boundary(params, n=...)`` of ``console.safety``); this module
only asks it and reshapes the answer to what uPlot's aligned mode draws: one sorted force grid from 0 to
``F_max`` with the largest safe velocity into the tissue (approach and contact) and the smallest one (contact
only: NaN below ``F_min``). The layer's parameters are the bounds in force plus the fields of the snapshot's
``safety.params`` object when the world publishes one, else the simulated world's defaults (tool mass,
force limit, stiffness range). Bounds the layer refuses leave NaN curves, and the plot shows the state point
alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from console.safety.boundary import safe_set_boundary
from console.safety.hybrid import SafetyParams
from console.sim.world import WorldParams

#: Points along the force axis (contact part; the approach part gets a tenth).
N_POINTS = 64


def _world_defaults() -> dict:
    p = WorldParams()
    return {
        "m_kg": p.slave_mass_kg,
        "tau_max_n": p.slave_force_limit_n,
        "k_min_n_per_m": p.safety_k_min_n_per_m,
        "k_max_n_per_m": p.safety_k_max_n_per_m,
    }


def safety_params(params_cls, safety: dict):
    """The layer's parameters for the bounds in force (and the plant's, see the module docstring)."""
    fields = {f.name for f in dataclasses.fields(params_cls)}
    plant = safety.get("params") or _world_defaults()
    values = {**plant, "f_min_n": float(safety["f_min_n"]), "f_max_n": float(safety["f_max_n"])}
    return params_cls(**{k: v for k, v in values.items() if k in fields})


def phase_curves(safety: dict, n: int = N_POINTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(force_n, v_min_m_s, v_max_m_s)`` over ``[0, F_max]`` for the safety settings in force."""
    try:
        params = safety_params(SafetyParams, safety)
    except ValueError:  # bounds the layer refuses (a snapshot of another build): no curves
        params = None
    if params is not None:
        return _curves(safe_set_boundary(params, n=n))
    f = np.linspace(0.0, float(safety["f_max_n"]), n)
    return f, np.full(n, np.nan), np.full(n, np.nan)


def _curves(b: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f_c = np.asarray(b["contact_force_n"], dtype=float)
    f_a = np.asarray(b["approach_force_n"], dtype=float)[:-1]  # its last point is the contact's first
    f = np.concatenate([f_a, f_c])
    hi = np.concatenate([np.asarray(b["approach_upper_m_s"], dtype=float)[:-1], b["contact_upper_m_s"]])
    lo = np.concatenate([np.full(f_a.shape, np.nan), np.asarray(b["contact_lower_m_s"], dtype=float)])
    return f, lo, hi
