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


# What a run's curves show (the PNG and `ams view`): metrics.jsonl key → title. The
# frame-0 evaluation comes first: it is what `ams eval` measures, which the training
# episodes (random start frames) do not predict.
RUN_CURVES = {"Eval/success_pct": "success from frame 0 (%)",
              "Eval/frames_tracked_pct": "frames tracked from frame 0 (%)",
              "Eval/g_mpjpe_mm": "g-MPJPE from frame 0 (mm)",
              "Reward/total": "reward per step",
              "Episode/success": "episode success (random starts)",
              "Episode/mean_error_m": "episode error (m)"}


def training_curves(run: Path, path: Path | None = None) -> Path | None:
    """The curves of RUN_CURVES per iteration (None before the first logged row)."""
    rows = read_rows(run / "metrics.jsonl")
    if not rows:
        return None
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), constrained_layout=True)
    for ax, (key, label) in zip(axes.flat, RUN_CURVES.items(), strict=True):
        iterations, values = series(rows, key)
        if len(iterations):
            ax.plot(iterations, values, marker="." if key.startswith("Eval/") else None)
        ax.set_xlabel("iteration")
        ax.set_title(label)
    return save_figure(fig, path or run / "training_curves.png")


def per_clip_frames(rows: list[dict]) -> tuple[list[str], np.ndarray, np.ndarray] | None:
    """(clip names, evaluation iterations (K,), frames tracked % (M, K)) of the frame-0
    evaluations; a clip missing from an evaluation is NaN."""
    from ams.evaluate.curve import PER_CLIP_PREFIX as head
    from ams.evaluate.curve import PER_CLIP_SUFFIX as tail

    evaluations = [r for r in rows if "Eval/success_pct" in r]
    names = sorted({k[len(head):-len(tail)] for r in evaluations for k in r
                    if k.startswith(head) and k.endswith(tail)})
    if not names:
        return None
    table = np.array([[r.get(f"{head}{n}{tail}", np.nan) for r in evaluations]
                      for n in names], dtype=float)
    return names, np.array([r["iteration"] for r in evaluations], dtype=float), table


def evaluation_per_clip(run: Path, path: Path | None = None) -> Path | None:
    """Frames tracked from frame 0, clip by clip, at each evaluation: where a clip is
    learned, and where learning another costs it (None before the first evaluation)."""
    table = per_clip_frames(read_rows(run / "metrics.jsonl"))
    if table is None:
        return None
    names, iterations, frames = table
    fig, ax = plt.subplots(figsize=(10, 0.9 + 0.3 * len(names)), constrained_layout=True)
    # Cell edges halfway between evaluations (the last one may be off the interval).
    middle = (iterations[1:] + iterations[:-1]) / 2
    half = (iterations[1] - iterations[0]) / 2 if len(iterations) > 1 else 0.5
    edges = np.concatenate([[iterations[0] - half], middle,
                            [iterations[-1] + (iterations[-1] - middle[-1]
                                               if len(middle) else half)]])
    image = ax.pcolormesh(edges, np.arange(len(names) + 1) - 0.5, frames, cmap="viridis",
                          vmin=0, vmax=100)
    ax.set_ylim(len(names) - 0.5, -0.5)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_xlabel("iteration")
    ax.set_title("frames tracked from frame 0 (%), per training clip")
    fig.colorbar(image, ax=ax, fraction=0.03)
    return save_figure(fig, path or run / "evaluation_per_clip.png")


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
