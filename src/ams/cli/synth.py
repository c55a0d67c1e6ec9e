"""`ams synth` and `ams bench synth`: synthetic balance motions (Algorithm 1)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ams.cli.common import (
    RobotOpt,
    bench_app,
    console,
    err,
)
from ams.errors import AmsError
from ams.robot.g1 import DEFAULT_ROBOT


def synth(
    out: Annotated[Path, typer.Option("--out", help="Library folder to create or fill.")],
    count: Annotated[int, typer.Option("--count", help="Accepted clips wanted in total.")] = 100,
    robot: RobotOpt = DEFAULT_ROBOT,
    seed: Annotated[int, typer.Option(help="Clip i depends only on (seed, i).")] = 0,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 1,
    sheet: Annotated[int, typer.Option(help="Clips on the PNG contact sheet (0: none).")] = 4,
    fps: Annotated[float | None, typer.Option(
        help="Clip frame rate (the library's) [default: 50].")] = None,
    segment_s: Annotated[float | None, typer.Option(
        help="Seconds of the init→target part [default: 3].")] = None,
    hold_s: Annotated[float | None, typer.Option(
        help="Seconds holding the target pose [default: 1].")] = None,
    reverse: Annotated[bool, typer.Option(help="Append the init→target part reversed.")] = True,
    split: Annotated[str, typer.Option(help="train, test or ood (held-out clips: another "
                                             "seed, --split test)")] = "train",
) -> None:
    """Synthetic balance motions (Algorithm 1): resumable, deterministic per seed."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from ams.motion.library import SPLITS, Library
    from ams.synth.config import layout_config
    from ams.synth.generate import clip_name, existing_indices, run_synth
    from ams.synth.sheet import contact_sheet

    cfg = layout_config(fps, segment_s, hold_s, reverse)  # bad options: before any output
    if split not in SPLITS:
        raise AmsError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    if count < 0 or workers < 1:
        raise AmsError(f"--count must be ≥ 0 and --workers ≥ 1, got {count} and {workers}")
    if out.exists() and not out.is_dir():
        raise AmsError(f"{out}: is a file, not a library folder")
    with Progress(TextColumn("{task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total}"), TimeRemainingColumn(),
                  console=err, transient=True) as progress:
        task = progress.add_task("synth", total=count)

        def update(_outcome, summary) -> None:
            progress.update(task, completed=summary.existing + summary.accepted,
                            description=f"synth · accepted {summary.acceptance:.0%} "
                                        f"of {summary.tried}")

        summary = run_synth(out, count, robot, seed, workers, cfg=cfg, on_outcome=update,
                             split=split)
    if summary.tried == 0:
        console.print(f"{out}: already has {summary.existing} clips of {robot} seed {seed}",
                      soft_wrap=True)
        return
    table = Table("result", "samples", title=f"ams synth → {out}")
    table.add_row("accepted", str(summary.accepted), style="bold")
    for reason, n in sorted(summary.rejected.items()):
        table.add_row(f"rejected: {reason}", str(n))
    console.print(table)
    console.print(f"{summary.accepted} accepted of {summary.tried} ({summary.acceptance:.0%}), "
                  f"{summary.clips_per_s:.2f} clips/s; {summary.existing + summary.accepted} "
                  f"clips of {robot} seed {seed} in {out}", soft_wrap=True)
    if sheet > 0:
        library = Library(out)
        names = [clip_name(robot, seed, i) for i in existing_indices(library, robot, seed)[:sheet]]
        path = contact_sheet([library.load(n) for n in names], out / "contact_sheet.png", cfg)
        console.print(f"contact sheet {path}", soft_wrap=True)


@bench_app.command("synth")
def bench_synth(
    robot: RobotOpt = DEFAULT_ROBOT,
    samples: Annotated[int, typer.Option(help="Samples timed after the warm-up.")] = 24,
    workers: Annotated[int, typer.Option(help="Worker processes (0: all cores).")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Steady-state accepted clips/s of `ams synth` and banded vs dense LM step."""
    from ams.synth.bench import bench_synth as run

    result = run(robot, samples, workers or None)
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        console.print(f"{key}: {value}")
