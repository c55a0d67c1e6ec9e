"""`ams ablate`: train and evaluate every Table I row under one budget and seed, then write
the table and a bar plot. Each row is an ordinary run folder, so an interrupted ablation
resumes row by row."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ams.atomic import write_text_atomic
from ams.evaluate.plots import ablation_bars
from ams.evaluate.run import evaluate_policy
from ams.evaluate.table import render, table_rows
from ams.learn import session
from ams.learn.config import TRAIN_PRESETS


def run_ablation(motions: Path, out: Path, budget: str = "laptop",
                 minutes_per_row: float | None = None, max_iterations: int | None = None,
                 seed: int = 0, presets: list[str] | None = None, num_envs: int | None = None,
                 on_row: Callable[[str, str], None] | None = None,
                 compile: bool | None = None) -> dict[str, str]:
    rows = presets or list(TRAIN_PRESETS)
    evals = []
    for preset in rows:
        run = out / "runs" / preset
        done = run / "eval" / "metrics.json"
        if not done.exists():
            if (run / "config.json").exists():
                trainer = session.resume(run, max_iterations, minutes_per_row)
            else:
                trainer = session.new_teacher(preset, motions, run, budget,
                                              max_iterations=max_iterations,
                                              time_limit_min=minutes_per_row, seed=seed,
                                              num_envs=num_envs, compile=compile)
            if on_row:
                on_row(preset, "training")
            trainer.train()
            if on_row:
                on_row(preset, "evaluating")
            evaluate_policy(run, motions, run / "eval", seed=seed)
        evals.append(run / "eval")
    rendered = render(table_rows(evals))
    for ext, text in rendered.items():
        write_text_atomic(out / f"table.{ext}", text)
    ablation_bars(evals, out / "ablation.png")
    return rendered
