"""PNG plots for runs and evaluations: people look rather than read."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ams.evaluate.metrics import RolloutMetrics  # noqa: E402


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path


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
    return _save(fig, path)


def training_curves(run: Path, path: Path | None = None) -> Path | None:
    """Reward, success, error and sampling entropy per iteration (None before the first)."""
    metrics = run / "metrics.jsonl"
    if not metrics.exists():
        return None
    rows = [json.loads(line) for line in metrics.read_text().splitlines()]
    keys = [("Reward/total", "reward per step"), ("Episode/success", "episode success"),
            ("Episode/mean_error_m", "mean body error (m)"),
            ("Adaptive/sampling_entropy", "sampling entropy")]
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3))
    for ax, (key, label) in zip(axes, keys, strict=True):
        points = [(r["iteration"], r[key]) for r in rows if key in r]
        if points:
            ax.plot(*zip(*points, strict=True))
        ax.set_xlabel("iteration")
        ax.set_title(label)
    return _save(fig, path or run / "training_curves.png")


def sampling_evolution(run: Path, path: Path | None = None) -> Path | None:
    """Per-motion sampling probabilities over training (from sampling_history.jsonl)."""
    history = run / "sampling_history.jsonl"
    if not history.exists():
        return None
    rows = [json.loads(line) for line in history.read_text().splitlines()]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    iterations = [r["iteration"] for r in rows]
    for i, name in enumerate(rows[0]["motions"]):
        ax.plot(iterations, [r["probs"][i] for r in rows], label=name)
    ax.set_xlabel("iteration")
    ax.set_ylabel("sampling probability")
    if len(rows[0]["motions"]) <= 12:
        ax.legend(fontsize=6, ncol=2)
    return _save(fig, path or run / "sampling_probabilities.png")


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
    return _save(fig, path)
