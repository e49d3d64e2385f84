"""Task metrics of teleoperation experiments (report 5.2.2), pure functions over recorded arrays.

Convention: **time on axis 0**, ``(n_t, ...)``; everything after it is kept (batch and Cartesian axes)
unless ``vector=True``, in which case the last axis is a vector component axis and forces and errors are
taken by Euclidean norm over it. Results are keyed with unit suffixes and have the shape of one sample
(minus the vector axis).
References: Cavusoglu 1997 section 5.2.2 (completion time, peak force, sum of squared forces, number of
errors); Das et al. 1992; Lawn & Hannaford 1993.
"""

from __future__ import annotations

import numpy as np


def _mag(a: np.ndarray, vector: bool) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return np.linalg.norm(a, axis=-1) if vector else np.abs(a)


def count_events(mask: np.ndarray) -> np.ndarray:
    """Number of rising edges of a boolean record along axis 0 (a mask true from the start counts once)."""
    mask = np.asarray(mask, dtype=bool)
    prev = np.concatenate([np.zeros_like(mask[:1]), mask[:-1]], axis=0)
    return np.sum(mask & ~prev, axis=0)


def completion_time_s(t_s: np.ndarray, error: np.ndarray, tol: float, vector: bool = False) -> np.ndarray:
    """First time after which ``|error| <= tol`` holds to the end of the record (nan if it never settles)."""
    t_s = np.asarray(t_s, dtype=float)
    outside = _mag(error, vector) > tol
    n = outside.shape[0]
    # Index of the last sample outside the band; settled from the next one on.
    last_out = n - 1 - np.argmax(outside[::-1], axis=0)
    settled_idx = np.where(np.any(outside, axis=0), last_out + 1, 0)
    return np.where(settled_idx < n, t_s[np.minimum(settled_idx, n - 1)], np.nan)


def peak_force_n(force: np.ndarray, vector: bool = False) -> np.ndarray:
    return np.max(_mag(force, vector), axis=0)


def sum_sq_force_n2_s(force: np.ndarray, dt_s: float, vector: bool = False) -> np.ndarray:
    """``sum F^2 dt`` (N^2 s)."""
    return np.sum(_mag(force, vector) ** 2, axis=0) * dt_s


def error_count(
    force: np.ndarray,
    force_limit_n: np.ndarray | float = np.inf,
    contact_threshold_n: float | None = None,
    vector: bool = False,
) -> np.ndarray:
    """Errors as events, not samples: each excursion above ``force_limit_n`` counts once, and, with a
    ``contact_threshold_n``, each loss of contact after the first contact (force falling below it) too."""
    mag = _mag(force, vector)
    errors = count_events(mag > force_limit_n)
    if contact_threshold_n is not None:
        touching = mag > contact_threshold_n
        drops = count_events(~touching) - (~touching[0]).astype(int)  # the free start is no drop
        errors = errors + np.maximum(drops, 0)
    return errors


def rms(a: np.ndarray, vector: bool = False) -> np.ndarray:
    return np.sqrt(np.mean(_mag(a, vector) ** 2, axis=0))


def task_metrics(
    t_s: np.ndarray,
    force: np.ndarray,
    *,
    position_error: np.ndarray | None = None,
    force_error: np.ndarray | None = None,
    target_error: np.ndarray | None = None,
    tol_m: float = 1e-3,
    energy: np.ndarray | None = None,
    force_limit_n: np.ndarray | float = np.inf,
    contact_threshold_n: float | None = None,
    dt_s: float | None = None,
    vector: bool = False,
) -> dict[str, np.ndarray]:
    """All task metrics of one record.

    ``force``: interaction force at the slave. ``position_error``: master-slave tracking error,
    ``force_error``: felt minus interaction force, ``target_error``: distance to the task's target (for the
    completion time, within ``tol_m``), ``energy``: passivity-observer energy record. Missing inputs give
    nan. ``passivity_energy_j`` is the final observed energy and ``passivity_energy_min_j`` its minimum (a
    negative value means the teleoperator generated energy).
    """
    t_s = np.asarray(t_s, dtype=float)
    dt = float(dt_s) if dt_s is not None else float(t_s[1] - t_s[0]) if len(t_s) > 1 else 0.0
    one = _mag(force, vector)[0]
    nan = np.full(np.shape(one), np.nan)
    out = {
        "completion_time_s": nan
        if target_error is None
        else completion_time_s(t_s, target_error, tol_m, vector),
        "peak_force_n": peak_force_n(force, vector),
        "sum_sq_force_n2_s": sum_sq_force_n2_s(force, dt, vector),
        "errors": error_count(force, force_limit_n, contact_threshold_n, vector),
        "position_rms_m": nan if position_error is None else rms(position_error, vector),
        "force_rms_n": nan if force_error is None else rms(force_error, vector),
        "passivity_energy_j": nan,
        "passivity_energy_min_j": nan,
    }
    if energy is not None:
        e = np.asarray(energy, dtype=float)
        e = np.sum(e, axis=-1) if vector else e
        out["passivity_energy_j"] = e[-1]
        out["passivity_energy_min_j"] = np.min(e, axis=0)
    return out
