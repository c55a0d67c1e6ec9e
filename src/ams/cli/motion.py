"""`ams motion import|mirror|ls|check`: clips and libraries."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Column, Table

from ams.cli.common import (
    RobotOpt,
    console,
    motion_app,
    positive,
    report_warnings,
)
from ams.errors import AmsError
from ams.robot.g1 import DEFAULT_ROBOT


@motion_app.command("import")
def motion_import(
    sources: Annotated[list[Path], typer.Argument(help="Motion files (.npz, .pkl) or folders.")],
    into: Annotated[Path, typer.Option("--into", help="Library folder to create or extend.")],
    source: Annotated[str, typer.Option(help="mocap or synthetic")] = "mocap",
    split: Annotated[str, typer.Option(help="train, test or ood")] = "train",
    robot: RobotOpt = DEFAULT_ROBOT,
    fps: Annotated[float, typer.Option(help="Target frame rate.")] = 50.0,
) -> None:
    """Import motions into a library. All files are read before anything is written."""
    from ams.motion.clip import SOURCES
    from ams.motion.importers import import_motions
    from ams.motion.library import SPLITS, Library
    from ams.robot import load_robot

    positive("--fps", fps)
    if source not in SOURCES:
        raise AmsError(f"--source must be one of {', '.join(SOURCES)}, got {source!r}")
    if split not in SPLITS:
        raise AmsError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    library = Library(into)
    target = load_robot(robot)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clips = import_motions(sources, target, fps, source)
    report_warnings(caught)
    changed = 0
    for clip in clips:
        changed += library.add(clip, split)[1]
    library.save()
    console.print(f"{len(clips)} clips in {into} ({changed} written, "
                  f"{len(clips) - changed} unchanged)")


@motion_app.command("mirror")
def motion_mirror(
    library: Annotated[Path, typer.Argument(help="Library folder.")],
    split: Annotated[str, typer.Option(help="Mirror the clips of this split.")] = "train",
) -> None:
    """Add each clip's left-right mirror image (NAME_mirrored, same split) to the library."""
    from ams.motion.library import Library
    from ams.task.mirror import mirror_library

    mirrored, changed = mirror_library(Library.open(library), split)
    console.print(f"{mirrored} mirrored clips in {library} ({changed} written)")


@motion_app.command("ls")
def motion_ls(library: Annotated[Path, typer.Argument(help="Library folder.")]) -> None:
    """Clips and seconds per source and split."""
    from ams.motion.library import Library

    lib = Library.open(library)
    table = Table("source", "split", "clips", "seconds", title=str(library))
    total_clips, total_seconds = 0, 0.0
    for source, split, count, seconds in lib.summary():
        table.add_row(source, split, str(count), f"{seconds:.1f}")
        total_clips += count
        total_seconds += seconds
    table.add_row("all", "all", str(total_clips), f"{total_seconds:.1f}", style="bold")
    console.print(table)


@motion_app.command("check")
def motion_check(
    path: Annotated[Path, typer.Argument(help="A clip (.npz) or a library.")],
    dynamic: Annotated[bool, typer.Option(
        "--dynamic", help="Also report what the floor must do for each valid clip: the "
        "share of frames whose required centre of pressure (MuJoCo inverse dynamics) lies "
        "beyond 2/5/10 cm outside the soles in contact, the longest airborne stretch and "
        "the friction needed.")] = False,
) -> None:
    """Validate clips: one line per problem; exit code 1 if any clip is invalid."""
    from ams.motion.clip import load_clip
    from ams.motion.library import MANIFEST, Library
    from ams.motion.validate import check_clip

    if path.is_dir() or path.name == MANIFEST:
        valid, problems, checked = Library.open(path if path.is_dir() else path.parent).check()
    else:
        valid, problems, checked = [], [], 1
        try:
            clip = load_clip(path)
            problems = [f"{path}: {p}" for p in check_clip(clip)]
            if not problems:
                valid.append(clip)
        except AmsError as exc:
            problems = [str(exc)]
    for line in problems:
        print(line)
    if dynamic and valid:
        _print_dynamic(valid)
    bad = len({p.split(":")[0] for p in problems})
    print(f"{checked} clips checked, {bad} invalid")
    if problems:
        raise typer.Exit(1)


def _print_dynamic(clips: list) -> None:
    from ams.robot import load_robot
    from ams.robot.dynamics import dynamic_report

    table = Table(Column("clip", no_wrap=True), "source", "CoP >2 cm", ">5 cm", ">10 cm",
                  "airborne s", "force, no foot down s", "friction μ",
                  title="required ground wrench (inverse dynamics)")
    for clip in sorted(clips, key=lambda c: c.name):
        s = dynamic_report(load_robot(clip.robot), clip.root_pos, clip.root_quat,
                           clip.joint_pos, clip.contacts, clip.fps).summary()
        table.add_row(clip.name, clip.source, f"{s['cop_beyond_2cm']:.1%}",
                      f"{s['cop_beyond_5cm']:.1%}", f"{s['cop_beyond_10cm']:.1%}",
                      f"{s['longest_airborne_s']:.2f}", f"{s['longest_unsupported_s']:.2f}",
                      f"{s['max_friction_ratio']:.2f}")
    (console if console.is_terminal else Console(width=160)).print(table)
