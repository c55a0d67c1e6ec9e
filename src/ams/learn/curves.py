"""PNG curves of a training run: people look rather than read."""

from __future__ import annotations

import json
from pathlib import Path

from ams.plotting import plt, save_figure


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
    return save_figure(fig, path or run / "training_curves.png")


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
    return save_figure(fig, path or run / "sampling_probabilities.png")
