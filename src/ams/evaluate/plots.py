"""PNG plots of evaluations: per-motion errors and ablation bars."""

from __future__ import annotations

from pathlib import Path

from ams.evaluate.metrics import RolloutMetrics
from ams.plotting import plt, save_figure


def error_histogram(results: list[RolloutMetrics], path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, key, label in ((axes[0], "g_mpjpe_mm", "g-MPJPE (mm)"),
                           (axes[1], "mpjpe_mm", "MPJPE (mm)")):
        for source, color in (("mocap", "tab:blue"), ("synthetic", "tab:orange")):
            values = [getattr(r, key) for r in results if r.source == source]
            if values:
                ax.hist(values, bins=20, alpha=0.6, color=color, label=source)
        ax.set_xlabel(label)
        ax.set_ylabel("motions")
        ax.legend()
    fig.suptitle("Per-motion tracking error")
    return save_figure(fig, path)


def ablation_bars(evals: list[Path], path: Path) -> Path:
    """g-MPJPE and success per Table I row, MoCap and Synthetic side by side."""
    from ams.evaluate.table import ROW_NAMES, load_metrics

    data = [load_metrics(e) for e in evals]
    names = [ROW_NAMES.get(d.get("preset", ""), d.get("preset", "?")) for d in data]
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.5 * len(names) + 1.5))
    for ax, metric, label in ((axes[0], "g_mpjpe_mm", "g-MPJPE (mm)"),
                              (axes[1], "success_pct", "success (%)")):
        for k, (group, color) in enumerate((("mocap", "tab:blue"),
                                            ("synthetic", "tab:orange"))):
            values = [d["groups"].get(group, {}).get(metric, 0.0) for d in data]
            ax.barh([i + 0.4 * k for i in range(len(names))], values, height=0.4,
                    color=color, label=group)
        ax.set_yticks([i + 0.2 for i in range(len(names))], names, fontsize=7)
        ax.set_xlabel(label)
        ax.legend(fontsize=7)
    fig.suptitle("Table I rows under one budget")
    return save_figure(fig, path)
