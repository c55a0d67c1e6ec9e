"""`ams eval|table|ablate|demo`: the paper's metrics, its Table I and the demo."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ams.cli.common import (
    BackendOpt,
    CompileOpt,
    DeviceOpt,
    EnvsOpt,
    IterOpt,
    RobotOpt,
    SeedOpt,
    console,
)
from ams.demo import DEMO_NUM_ENVS, DEMO_TRAIN_MINUTES
from ams.robot.g1 import DEFAULT_ROBOT


def eval_command(
    policy: Annotated[Path, typer.Option("--policy", help="Teacher or student run folder.")],
    motions: Annotated[Path, typer.Option("--motions", help="Motion library.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for metrics.json and plots.")],
    split: Annotated[str | None, typer.Option(help="Only this split (default: all).")] = None,
    randomize: Annotated[bool, typer.Option(help="Domain randomisation on.")] = False,
    save_rollouts: Annotated[bool, typer.Option(help="Write each rollout's frames.")] = False,
    seed: SeedOpt = None,
    checkpoint: Annotated[str, typer.Option(
        help="latest (the run's last state), best (its best frame-0 evaluation on the "
             "training clips, kept by ams train) or an iteration number (550)")] = "latest",
    backend: BackendOpt = None,
    device: DeviceOpt = None,
    latency_ms: Annotated[float, typer.Option(
        "--latency-ms", help="Command latency of every rollout, as ams play's (default: "
                             "none, whatever the policy trained with).")] = 0.0,
    start: Annotated[str, typer.Option(
        help="exact: each clip from its first state (the paper's rule); rest: from its "
             "first pose standing still, as a deployed policy takes over")] = "exact",
    limits: Annotated[str, typer.Option(
        help="The joints' stops: trained (the run's own scene), soft (the MJCF's) or "
             "stiff (as ams play --stiff-limits)")] = "trained",
) -> None:
    """Evaluate a policy with the paper's metrics per split (MoCap, Synthetic, All, OOD)."""
    import torch

    from ams.evaluate.run import evaluate_policy
    from ams.evaluate.table import render, table_rows
    from ams.task.config import Runtime

    torch.set_num_threads(1)
    evaluate_policy(policy, motions, out, split, randomize, save_rollouts, seed or 0,
                    checkpoint, runtime=Runtime(backend=backend or "cpu",
                                                device=device or "cpu"),
                    latency_ms=latency_ms, start=start, limits=limits)
    print(render(table_rows([out]))["md"], end="")
    console.print(f"metrics in {out / 'metrics.json'}, per motion in {out / 'per_motion.csv'}")


def table(
    sources: Annotated[list[Path], typer.Argument(help="Evaluation or run folders.")],
    out: Annotated[Path | None, typer.Option(help="Write table.md, .csv, .tex here.")] = None,
) -> None:
    """The paper's Table I layout (best value bold) as Markdown, CSV and LaTeX."""
    from ams.atomic import write_text_atomic
    from ams.evaluate.table import render, table_rows

    rendered = render(table_rows(sources))
    print(rendered["md"], end="")
    if out:
        for ext, text in rendered.items():
            write_text_atomic(out / f"table.{ext}", text)


def ablate(
    motions: Annotated[Path, typer.Option("--motions", help="Motion library.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for runs, table and plot.")],
    budget: Annotated[str, typer.Option(help="laptop or gpu")] = "laptop",
    minutes_per_row: Annotated[float | None, typer.Option(
        help="Training time per Table I row.")] = None,
    max_iterations: IterOpt = None,
    seed: SeedOpt = None,
    presets: Annotated[str | None, typer.Option(
        help="Comma-separated rows (default: all of Table I).")] = None,
    num_envs: EnvsOpt = None,
    compile_task: CompileOpt = None,
) -> None:
    """Train and evaluate every Table I row under one budget and seed; table + bar plot."""
    import torch

    from ams.evaluate.ablate import run_ablation

    torch.set_num_threads(1)
    rows = presets.split(",") if presets else None
    rendered = run_ablation(motions, out, budget, minutes_per_row, max_iterations, seed or 0,
                            rows, num_envs, on_row=lambda p, stage: console.print(f"{p}: {stage}"),
                            compile=compile_task)
    print(rendered["md"], end="")
    console.print(f"table and plot in {out}")


def demo(
    out: Annotated[Path, typer.Option(help="Folder for the demo's artefacts.")] = Path("demo"),
    robot: RobotOpt = DEFAULT_ROBOT,
    train_minutes: Annotated[float, typer.Option(help="Teacher training time.")
                             ] = DEMO_TRAIN_MINUTES,
    num_envs: Annotated[int, typer.Option(help="Training environments.")] = DEMO_NUM_ENVS,
) -> None:
    """The whole pipeline at laptop scale: synth, retarget, library, train, eval, report."""
    import torch

    from ams.demo import run_demo

    torch.set_num_threads(1)
    path = run_demo(out, robot, train_minutes, num_envs, log=lambda line: console.print(
        line, highlight=False, soft_wrap=True))
    console.print(f"report: {path}")
