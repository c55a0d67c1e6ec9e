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
    from ams.motion.importers import import_file
    from ams.motion.library import SPLITS, Library
    from ams.motion.validate import check_clip
    from ams.robot import load_robot

    positive("--fps", fps)
    if source not in SOURCES:
        raise AmsError(f"--source must be one of {', '.join(SOURCES)}, got {source!r}")
    if split not in SPLITS:
        raise AmsError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    files: list[Path] = []
    for item in sources:
        files += sorted(item.rglob("*.np[z]")) + sorted(item.rglob("*.pkl")) \
            if item.is_dir() else [item]
    if not files:
        raise AmsError("no motion files found in " + ", ".join(map(str, sources)))
    library = Library(into)
    target = load_robot(robot)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clips = []
        for path in files:
            for clip in import_file(path, target, fps, source):
                problems = check_clip(clip)  # import refuses what check would refuse
                if problems:
                    raise AmsError(f"{path}: {clip.name}: {problems[0]}")
                clips.append(clip)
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
    from ams.motion.validate import check_clip
    from ams.robot import load_robot
    from ams.task.mirror import MIRRORED_SUFFIX, mirror_clip

    lib = Library.open(library)
    names = [n for n, e in lib.entries.items() if e.split == split
             and not n.endswith(MIRRORED_SUFFIX)]
    if not names:
        raise AmsError(f"{library}: no clips to mirror in split {split!r}")
    mirrored = []
    for name in names:
        problems = lib.verify_entry(lib.entries[name])
        clip = None if problems else lib.load(name)
        twin = None if problems else mirror_clip(clip, load_robot(clip.robot))
        problems = problems or check_clip(twin)
        if problems:
            raise AmsError(f"{library}: clip {name!r}: {problems[0]}")
        mirrored.append(twin)
    changed = sum(lib.add(twin, split)[1] for twin in mirrored)
    lib.save()
    console.print(f"{len(mirrored)} mirrored clips in {library} ({changed} written)")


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

    problems: list[str] = []
    valid = []
    checked = 0
    if path.is_dir() or path.name == MANIFEST:
        lib = Library.open(path if path.is_dir() else path.parent)
        for entry in lib.entries.values():
            checked += 1
            found = lib.verify_entry(entry)
            if not found:
                try:
                    clip = lib.load(entry.name)
                    found = check_clip(clip)
                    if clip.frames != entry.frames or abs(clip.fps - entry.fps) > 1e-9:
                        found.append("frames or fps differ from the manifest")
                    if not found:
                        valid.append(clip)
                except AmsError as exc:
                    found = [str(exc)]
            problems += [f"{entry.name}: {p}" for p in found]
        for name in lib.unlisted_files():
            checked += 1
            problems.append(f"{name}: clip file not listed in {MANIFEST} (a lost import?)")
    else:
        checked = 1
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
                  "airborne s", "friction μ", title="required ground wrench (inverse dynamics)")
    for clip in sorted(clips, key=lambda c: c.name):
        s = dynamic_report(load_robot(clip.robot), clip.root_pos, clip.root_quat,
                           clip.joint_pos, clip.contacts, clip.fps).summary()
        table.add_row(clip.name, clip.source, f"{s['cop_beyond_2cm']:.1%}",
                      f"{s['cop_beyond_5cm']:.1%}", f"{s['cop_beyond_10cm']:.1%}",
                      f"{s['longest_airborne_s']:.2f}", f"{s['max_friction_ratio']:.2f}")
    (console if console.is_terminal else Console(width=160)).print(table)
