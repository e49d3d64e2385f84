"""Pictures of a stability map (:mod:`console.sim.maps`): heat maps of each metric over two axes with the
two-port boundary drawn over them, and the Z-width plot (largest stable stiffness against delay).

Axes other than the two shown are fixed at one value (``fix``) or reduced (``reduce``: ``max`` or ``min``
over them; for the stability flags ``max`` reads "stable for some setting", ``min`` "for every setting").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: The metrics drawn, with their colour-bar labels.
METRICS = {
    "stable": "stable (simulated)",
    "growth_rate_per_s": "growth rate (1/s)",
    "peak_force_n": "peak contact force (N)",
    "position_rms_m": "position error, rms (m)",
    "transparency_error": "transparency error |Zt - Ze|/|Ze|, 0.5-10 Hz",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def reduced(da, keep: tuple[str, ...], reduce: str = "max", fix: dict | None = None):
    """``da`` with the dimensions outside ``keep`` fixed (``fix``: ``{dim: value}``, nearest) or reduced (a
    fix on a kept dimension is ignored: the picture shows that axis)."""
    held = {d: v for d, v in (fix or {}).items() if d in da.dims and d not in keep}
    if held:
        da = da.sel(held, method="nearest")
    others = [d for d in da.dims if d not in keep]
    if not others:
        return da
    if reduce not in ("max", "min"):
        raise ValueError(f"reduce must be max or min, got {reduce!r}")
    return getattr(da, reduce)(dim=others, skipna=True)


def _masked(da):
    """The values with the cells not yet computed (and the -1 of 'no answer') hidden; a growth rate of -inf
    (the motion died out entirely) is drawn as the map's fastest decay."""
    v = np.asarray(da.values, dtype=float)
    if da.dtype.kind == "i":
        v = np.where(v < 0, np.nan, v)
    finite = v[np.isfinite(v)]
    if finite.size:
        v = np.where(v == -np.inf, finite.min(), v)
    return np.ma.masked_invalid(v)


def _log_axis(values) -> bool:
    v = np.asarray(values, dtype=float)
    return v.size > 2 and v[0] > 0 and v[-1] / v[0] > 30


def plot_metric(ds, metric: str, path: str | Path, *, x: str = "delay_ms", y: str = "stiffness_n_per_m",
                reduce: str = "max", fix: dict | None = None) -> Path:  # fmt: skip
    """One panel per controller of ``metric`` over ``x`` and ``y``, the analytic boundary (continuous,
    dashed; at the sample time, dotted) over it when ``x`` is the delay and ``y`` the stiffness."""
    plt = _plt()
    names = [str(c) for c in ds["controller"].values]
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names) + 1.2, 3.6), squeeze=False)
    flag = metric == "stable"
    kind: Any
    if flag:
        from matplotlib.colors import ListedColormap
        from matplotlib.patches import Patch

        kind = ListedColormap(["#7a1f1f", "#e6f2e6"])  # not stable, stable
    else:
        kind = "viridis"
    for ax, name in zip(axes[0], names, strict=True):
        da = reduced(ds[metric].sel(controller=name), (y, x), reduce, fix).transpose(y, x)
        mesh = ax.pcolormesh(ds[x].values, ds[y].values, _masked(da), shading="nearest", cmap=kind,
                             vmin=0 if flag else None, vmax=1 if flag else None)  # fmt: skip
        if (x, y) == ("delay_ms", "stiffness_n_per_m"):
            _boundary(ax, ds, name, reduce, fix)
        ax.set_title(name)
        ax.set_xlabel(x)
        if _log_axis(ds[y].values):
            ax.set_yscale("log")
        if not flag:
            fig.colorbar(mesh, ax=ax, label=METRICS.get(metric, metric) if ax is axes[0][-1] else None)
    if flag:
        patches = [Patch(color="#e6f2e6", label="stable"), Patch(color="#7a1f1f", label="not stable")]
        fig.legend(handles=patches, loc="upper right", fontsize=8, ncol=2)
    axes[0][0].set_ylabel(y)
    held = ", ".join(f"{d} = {v:g}" for d, v in (fix or {}).items() if d not in (x, y))
    fig.suptitle(
        f"{METRICS.get(metric, metric)}; {held + '; ' if held else ''}other axes: {reduce}", fontsize=9
    )
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _boundary(ax, ds, name: str, reduce: str, fix: dict | None) -> None:
    """The largest stable one-way delay by the two-port analysis, per stiffness: half the continuous
    round-trip margin (dashed) and, at the sample time, the last delay of the grid before the sampled loop's
    first unstable one (dotted steps)."""
    margin = reduced(ds["margin_ms"].sel(controller=name), ("stiffness_n_per_m",), reduce, fix).values
    ks = ds["stiffness_n_per_m"].values
    delays = ds["delay_ms"].values
    sampled = reduced(ds["analytic_stable_1khz"].sel(controller=name), ("delay_ms", "stiffness_n_per_m"),
                      reduce, fix).transpose("stiffness_n_per_m", "delay_ms").values  # fmt: skip
    line = {"color": "#1f4fd8", "lw": 1.4}
    finite = np.isfinite(margin)
    drawn = False
    if finite.any():
        ax.plot(margin[finite] / 2, ks[finite], "--", label="two-port margin, continuous", **line)
        drawn = True
    edge = np.array([_stable_edge(row, delays) for row in sampled])
    if np.isfinite(edge).any():
        # Along the cells' own edges (midpoints, as the heat map draws them): a staircase per stiffness row.
        y_edges = _edges(ks)
        xs = np.repeat(edge, 2)
        ys = np.column_stack([y_edges[:-1], y_edges[1:]]).ravel()
        ax.plot(xs, ys, ":", label="two-port margin, sampled", **line)
        drawn = True
    if drawn:
        ax.set_xlim(delays[0], delays[-1])
        ax.legend(fontsize=7, loc="upper right")


def _stable_edge(flags: np.ndarray, delays: np.ndarray) -> float:
    """The cell edge between the last stable delay and the first unstable one (NaN: no boundary on the grid,
    or no answer)."""
    if np.any(flags < 0) or delays.size < 2:
        return np.nan
    bad = np.flatnonzero(flags != 1)
    if not bad.size:
        return np.nan
    return float(_edges(delays)[bad[0]])


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges of a ``shading="nearest"`` mesh: the midpoints, and half a step beyond each end."""
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return np.array([v[0] - 0.5, v[0] + 0.5]) if v.size else v
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def plot_zwidth(ds, path: str | Path, *, reduce: str = "max", fix: dict | None = None) -> Path:
    """Largest stable stiffness against delay, one line per controller: the simulation (solid) and the
    sampled two-port boundary (dashed); a controller stable on every stiffness of the grid is drawn at its
    top."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ks = ds["stiffness_n_per_m"].values
    delays = ds["delay_ms"].values
    for name in (str(c) for c in ds["controller"].values):
        for var, style in (("stable", "-o"), ("analytic_stable_1khz", "--")):
            flag = reduced(ds[var].sel(controller=name), ("delay_ms", "stiffness_n_per_m"), reduce, fix)
            flag = flag.transpose("delay_ms", "stiffness_n_per_m").values
            best = [ks[row == 1].max() if np.any(row == 1) else np.nan for row in flag]
            label = name if var == "stable" else f"{name}, two-port"
            ax.plot(delays, best, style, ms=3, label=label)
    ax.set_xlabel("one-way delay (ms)")
    ax.set_ylabel("largest stable tissue stiffness (N/m)")
    if _log_axis(ks):
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Z-width: the stiffness each controller holds stable under delay", fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def plot_all(
    ds,
    directory: str | Path,
    *,
    axes: tuple[str, str] = ("delay_ms", "stiffness_n_per_m"),
    reduce: str = "max",
    fix: dict | None = None,
) -> list[Path]:
    """``overview.png`` (the simulated stability, with the boundaries over delay x stiffness), one PNG per
    metric over ``axes`` (x, y) and ``zwidth.png`` into ``directory``."""
    x, y = axes
    for name in (x, y, *(fix or {})):
        if name not in ds.dims or name == "controller":
            raise ValueError(f"{name!r} is not an axis of this map; its axes: {', '.join(ds.dims)}")
    if x == y:
        raise ValueError("the two axes of a picture must differ")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    kw: dict[str, Any] = {"x": x, "y": y, "reduce": reduce, "fix": fix}
    out = [plot_metric(ds, "stable", d / "overview.png", **kw)]
    out += [plot_metric(ds, m, d / f"{m}.png", **kw) for m in METRICS if m != "stable"]
    out.append(plot_zwidth(ds, d / "zwidth.png", reduce=reduce, fix=fix))
    return out
