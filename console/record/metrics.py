"""The report's task metrics of a stretch of loop rows (a recording, or a re-run of one).

Recorded sessions and their re-runs are scored by the same function over the same columns, so a table
compares like with like. The definitions follow the headless experiments (``console.sim.experiment``):

- **tracking**: mapped master position minus measured slave tool tip (``position_rms_m``);
- **force error**: force felt at the master (``F_m``, slave coordinates, before power scaling) minus the
  interaction force, with ``F_e = -F_tissue`` (``force_rms_n``);
- **completion time**: when the slave tip settles, for good, within :data:`SETTLE_TOL_M` of where the
  operator's motion ends (the mapped master position of the last row);
- **errors**: each excursion above the safety layer's ``F_max`` and each loss of contact after the first;
- **passivity energy**: the observer's energy from the first row on (final and minimum).

References: Cavusoglu 1997, section 5.2.2; :func:`console.teleop.metrics.task_metrics`.
"""

from __future__ import annotations

import math

import numpy as np

from console.sim.samples import MODE_CODES, columns
from console.teleop.metrics import task_metrics

#: The fulcrum frame seen from the master base (``console.sim.world.R_FULCRUM_MASTER``).
R_FULCRUM_MASTER = np.diag([1.0, -1.0, -1.0])
#: A contact force above this counts as touching (same as the headless experiments).
CONTACT_THRESHOLD_N = 0.05
#: The completion band around the operator's final intended tool position.
SETTLE_TOL_M = 1e-3
#: The metrics of a table, in column order, with a short header and the display scale of each.
TABLE = (
    ("completion_time_s", "done (s)", 1.0),
    ("peak_force_n", "peak F (N)", 1.0),
    ("sum_sq_force_n2_s", "sum F^2 (N^2 s)", 1.0),
    ("errors", "errors", 1.0),
    ("position_rms_m", "track rms (mm)", 1e3),
    ("force_rms_n", "force rms (N)", 1.0),
    ("passivity_energy_j", "energy (J)", 1.0),
    ("passivity_energy_min_j", "min energy (J)", 1.0),
)


def row_metrics(
    rows: np.ndarray, scale: np.ndarray | float, f_max_n: np.ndarray | float, dt_s: float
) -> dict:
    """Metrics of ``rows`` ``(n, WIDTH)``; ``scale`` (motion scale) and ``f_max_n`` per row or constant."""
    n = len(rows)
    if n == 0:
        raise ValueError("no rows to score")
    t_s = np.arange(n) * dt_s
    s = np.broadcast_to(np.asarray(scale, dtype=float), (n,))
    f_env = columns(rows, "environment_force_n")
    # The master displays F_handle = -scale R^T F_m, so F_m = -R F_handle / scale (R is its own inverse).
    f_m = -(columns(rows, "feedback_force_n") @ R_FULCRUM_MASTER.T) / s[:, None]
    x_m = columns(rows, "mapped_position_m")
    x_s = columns(rows, "slave_position_m")
    energy = columns(rows, "passivity_energy_j")
    m = task_metrics(
        t_s, f_env, position_error=x_m - x_s, force_error=f_m + f_env, target_error=x_s - x_m[-1],
        tol_m=SETTLE_TOL_M, energy=(energy - energy[0])[:, None],
        force_limit_n=np.broadcast_to(np.asarray(f_max_n, dtype=float), (n,)),
        contact_threshold_n=CONTACT_THRESHOLD_N, dt_s=dt_s, vector=True,
    )  # fmt: skip
    out: dict[str, float | int | str | None] = {k: _number(v) for k, v in m.items()}
    codes = columns(rows, "mode_code")
    last = codes[-1]
    out["safety_override_samples"] = int(np.sum(columns(rows, "safety_active") > 0.5))
    out["final_mode"] = MODE_CODES[int(last)] if math.isfinite(last) and 0 <= last < len(MODE_CODES) else None
    out["duration_s"] = n * dt_s
    return out


def _number(v) -> float | int | None:
    x = float(np.asarray(v))
    if not math.isfinite(x):
        return None
    return int(x) if np.issubdtype(np.asarray(v).dtype, np.integer) else x


def trace(rows: np.ndarray, dt_s: float, rate_hz: float = 100.0) -> dict[str, list[float]]:
    """Curves for overlaid plots, decimated to ``rate_hz``: time (s), contact force magnitude (N),
    tracking error (m), passivity energy from the start (J) and the tool tip's depth (fulcrum z, m)."""
    step = max(1, round(1.0 / (rate_hz * dt_s)))
    r = rows[::step]
    energy = columns(rows, "passivity_energy_j")
    err = columns(r, "mapped_position_m") - columns(r, "slave_position_m")
    return {
        "t_s": (np.arange(0, len(rows), step) * dt_s).tolist(),
        "force_n": np.linalg.norm(columns(r, "environment_force_n"), axis=1).tolist(),
        "tracking_error_m": np.linalg.norm(err, axis=1).tolist(),
        "energy_j": (columns(r, "passivity_energy_j") - energy[0]).tolist(),
        "depth_m": columns(r, "slave_position_m")[:, 2].tolist(),
    }


def _cell(value, k: float) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{k * value:.4g}"


def format_table(result: dict, markdown: bool = False) -> str:
    """The comparison of :func:`console.record.rerun.compare` as a text (or markdown) table."""
    head = ["run", "controller", "delay (ms)", *(h for _, h, _ in TABLE)]
    lines = []
    runs = [("recorded", result["recorded"]), *((f"{i + 1}", r) for i, r in enumerate(result["runs"]))]
    for tag, run in runs:
        m = run["metrics"]
        if m is None:  # a pair whose simulation failed
            cells = [f"failed: {run.get('error')}"[:60], *([""] * (len(TABLE) - 1))]
        else:
            cells = [_cell(m.get(k), s) for k, _, s in TABLE]
        lines.append([tag, run["controller"], f"{run['delay_ms']:g}", *cells])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(row) + " |" for row in lines]
        return "\n".join(out)
    widths = [max(len(str(r[i])) for r in [head, *lines]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" if i < 2 else f"{{:>{w}}}" for i, w in enumerate(widths))
    out = [fmt.format(*head), "  ".join("-" * w for w in widths)]
    out += [fmt.format(*row).rstrip() for row in lines]
    return "\n".join(out)
