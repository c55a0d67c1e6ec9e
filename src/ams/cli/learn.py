"""`ams train` and `ams distill`: teacher and student runs with a progress bar."""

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
    SaveOpt,
    SeedOpt,
    TimeOpt,
    console,
    runtime_settings,
)
from ams.errors import AmsError


def _stop_on_sigterm() -> None:
    """SIGTERM (``kill``, ``timeout``, a scheduler's preemption) stops a run as Ctrl-C does:
    with a checkpoint to resume from, where by default it would kill the process between
    two checkpoints."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)


def _run_training(trainer, label: str) -> None:
    """Drive a trainer with a progress bar; Ctrl-C or SIGTERM saves a checkpoint and stops."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    _stop_on_sigterm()
    cfg = trainer.cfg
    with Progress(TextColumn(f"[bold]{label}[/]"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} it"), TimeRemainingColumn(),
                  TextColumn("{task.fields[status]}"), console=console) as bar:
        task = bar.add_task(label, total=cfg.max_iterations, completed=trainer.iteration,
                            status="")

        last_eval: dict = {}

        def update(iteration: int, logs: dict) -> None:
            status = f"reward {logs.get('Reward/total', 0):.3f}"
            if "Episode/length_s" in logs:
                status += f" · episodes {logs['Episode/length_s']:.1f} s"
            if "Eval/success_pct" in logs:
                last_eval.update(logs)
            if last_eval:
                status += (f" · from frame 0: success {last_eval['Eval/success_pct']:.0f} %, "
                           f"{last_eval['Eval/frames_tracked_pct']:.0f} % of frames")
            bar.update(task, completed=iteration, status=status)

        from ams.evaluate.curve import FrameZeroEvaluator

        reason = trainer.train(update, FrameZeroEvaluator(trainer.cfg.task, trainer.clips))
    console.print(f"{label} stopped ({reason}) at iteration {trainer.iteration}; "
                  f"run folder {trainer.run.root}")


def _start_or_resume(resume: Path | None, new, max_iterations: int | None,
                     time_limit: float | None, label: str) -> None:
    import torch

    from ams.learn import session

    torch.set_num_threads(1)
    trainer = session.resume(resume, max_iterations, time_limit) if resume else new()
    _run_training(trainer, label)


def train(
    motions: Annotated[Path | None, typer.Option("--motions", help="Motion library.")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="New run folder.")] = None,
    preset: Annotated[str, typer.Option(help="ams, general-only, all-rewards-all-data, "
                                             "no-as, no-ars, no-adaptive, omnih2o, hub")]
    = "ams",
    budget: Annotated[str, typer.Option(help="laptop or gpu")] = "laptop",
    num_envs: EnvsOpt = None, max_iterations: IterOpt = None, time_limit: TimeOpt = None,
    seed: SeedOpt = None,
    compile_task: CompileOpt = None,
    backend: BackendOpt = None,
    device: DeviceOpt = None,
    save_interval: SaveOpt = None,
    symmetry: Annotated[str | None, typer.Option(
        help="Left-right mirror symmetry: none, augment (mirrored samples) or loss "
             "(mirror loss); default: the budget's.")] = None,
    action_offset: Annotated[str | None, typer.Option(
        help="What a zero action commands: default (pose), reference (joints) or "
             "feedforward (joints + inverse-dynamics offset); default: the budget's.")] = None,
    settings: Annotated[list[str] | None, typer.Option(
        "--set", help="KEY=VALUE on top of the preset and budget, repeatable: a dotted path "
                      "of config.json (ppo.init_std=0.3, task.rewards.body_pos.weight=2).")]
    = None,
    resume: Annotated[Path | None, typer.Option("--resume", help="Continue this run.")] = None,
) -> None:
    """Train a PPO teacher with adaptive sampling and adaptive reward shaping."""
    from ams.learn import session

    def new():
        if motions is None or out is None:
            raise AmsError("ams train needs --motions LIB and --out RUN (or --resume RUN)")
        extra = runtime_settings(backend, device)
        return session.new_teacher(preset, motions, out, budget, num_envs=num_envs,
                                   max_iterations=max_iterations, time_limit_min=time_limit,
                                   seed=seed, compile=compile_task, save_interval=save_interval,
                                   symmetry=symmetry, action_offset=action_offset,
                                   settings=extra + (settings or []))

    _start_or_resume(resume, new, max_iterations, time_limit, "teacher")


def distill(
    teacher: Annotated[Path | None, typer.Option("--teacher", help="Teacher run folder.")]
    = None,
    out: Annotated[Path | None, typer.Option("--out", help="New student run folder.")] = None,
    motions: Annotated[Path | None, typer.Option(help="Library (default: the teacher's).")]
    = None,
    num_envs: EnvsOpt = None, max_iterations: IterOpt = None, time_limit: TimeOpt = None,
    seed: SeedOpt = None,
    teacher_checkpoint: Annotated[str, typer.Option(
        help="The teacher's latest, best (its best frame-0 evaluation) or N (iteration N's "
             "periodic checkpoint).")] = "latest",
    backend: BackendOpt = None,
    device: DeviceOpt = None,
    settings: Annotated[list[str] | None, typer.Option(
        "--set", help="KEY=VALUE on top of the teacher's config, repeatable "
                      "(distill_epochs=1, distill_learning_rate=3e-4).")] = None,
    resume: Annotated[Path | None, typer.Option("--resume", help="Continue this run.")] = None,
) -> None:
    """Distil a deployable student from a teacher by DAgger."""
    from ams.learn import session

    def new():
        if teacher is None or out is None:
            raise AmsError("ams distill needs --teacher RUN and --out RUN2 (or --resume RUN2)")
        return session.new_student(teacher, out, motions, teacher_checkpoint,
                                   num_envs=num_envs,
                                   max_iterations=max_iterations, time_limit_min=time_limit,
                                   seed=seed,
                                   settings=runtime_settings(backend, device) + (settings or []))

    _start_or_resume(resume, new, max_iterations, time_limit, "student")
