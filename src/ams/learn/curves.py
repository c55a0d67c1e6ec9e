"""PNG curves of a training run: people look rather than read."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ams.plotting import plt, save_figure


def read_rows(path: Path) -> list[dict]:
    """The records of a JSON-lines log; a last line still being written is skipped, so a
    run can be read while it trains."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows


def series(rows: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(iterations, values) of one logged key, where it was logged."""
    points = [(r["iteration"], r[key]) for r in rows if key in r]
    return (np.array([p[0] for p in points], dtype=float),
            np.array([p[1] for p in points], dtype=float))


def sampling_series(run: Path) -> tuple[list[str], np.ndarray, np.ndarray] | None:
    """(clip names, iterations (K,), probabilities (K, M)) from sampling_history.jsonl."""
    rows = read_rows(run / "sampling_history.jsonl")
    if not rows:
        return None
    names = rows[0]["motions"]
    rows = [r for r in rows if r["motions"] == names]
    return (names, np.array([r["iteration"] for r in rows], dtype=float),
            np.array([r["probs"] for r in rows], dtype=float))


def training_curves(run: Path, path: Path | None = None) -> Path | None:
    """Reward, success, error and sampling entropy per iteration (None before the first)."""
    rows = read_rows(run / "metrics.jsonl")
    if not rows:
        return None
    keys = [("Reward/total", "reward per step"), ("Episode/success", "episode success"),
            ("Episode/mean_error_m", "mean body error (m)"),
            ("Adaptive/sampling_entropy", "sampling entropy")]
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3))
    for ax, (key, label) in zip(axes, keys, strict=True):
        iterations, values = series(rows, key)
        if len(iterations):
            ax.plot(iterations, values)
        ax.set_xlabel("iteration")
        ax.set_title(label)
    return save_figure(fig, path or run / "training_curves.png")


def sampling_evolution(run: Path, path: Path | None = None) -> Path | None:
    """Per-motion sampling probabilities over training (from sampling_history.jsonl)."""
    history = sampling_series(run)
    if history is None:
        return None
    names, iterations, probs = history
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for i, name in enumerate(names):
        ax.plot(iterations, probs[:, i], label=name)
    ax.set_xlabel("iteration")
    ax.set_ylabel("sampling probability")
    if len(names) <= 12:
        ax.legend(fontsize=6, ncol=2)
    return save_figure(fig, path or run / "sampling_probabilities.png")
