"""Overlaid plots of a comparison: contact force, tracking error and passivity energy of every run.

Drawn with matplotlib's Agg backend (no display needed) into a PNG; the recorded session is the dashed
black curve, each re-run a coloured one.
"""

from __future__ import annotations

from pathlib import Path

PANELS = (
    ("force_n", "contact force |F| (N)", 1.0),
    ("tracking_error_m", "tracking error (mm)", 1e3),
    ("energy_j", "passivity energy (J)", 1.0),
)


def _label(run: dict) -> str:
    return f"{run['controller']} @ {run['delay_ms']:g} ms"


def plot_comparison(result: dict, path: str | Path, *, title: str | None = None, dpi: int = 110) -> Path:
    """Write the overlaid curves of :func:`console.record.rerun.compare`'s ``result`` to ``path``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(9, 2.6 * len(PANELS)), sharex=True)
    try:
        cmap = plt.get_cmap("tab10" if len(result["runs"]) <= 10 else "tab20")
        for ax, (key, ylabel, k) in zip(axes, PANELS, strict=True):
            rec = result["recorded"]["trace"]
            ax.plot(
                rec["t_s"],
                [k * v for v in rec[key]],
                "k--",
                lw=1.2,
                label=f"recorded ({_label(result['recorded'])})",
            )
            for i, run in enumerate(result["runs"]):
                tr = run["trace"]
                if tr is None:  # a pair that failed
                    continue
                ax.plot(
                    tr["t_s"], [k * v for v in tr[key]], color=cmap(i % cmap.N), lw=1.0, label=_label(run)
                )
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time (s)")
        axes[0].legend(fontsize=7, ncol=2, loc="upper right")
        fig.suptitle(title or f"Re-runs of {result.get('recording') or 'a recording'}")
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return path
