"""`ams retarget` and `ams bench retarget`: human MoCap onto the G1."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ams.cli.common import (
    RobotOpt,
    bench_app,
    console,
    err,
    positive,
)
from ams.errors import AmsError
from ams.retarget import BALANCE_FILTER, BALLISTIC_FLIGHTS, FROUDE_TIME
from ams.robot.g1 import DEFAULT_ROBOT


def retarget(
    sources: Annotated[list[Path], typer.Argument(help="Human MoCap files or folders.")],
    out: Annotated[Path, typer.Option("--out", help="Library folder to create or extend.")],
    fmt: Annotated[str, typer.Option("--format", help="bvh, amass or joints")] = "bvh",
    robot: RobotOpt = DEFAULT_ROBOT,
    fps: Annotated[float, typer.Option(help="Output frame rate.")] = 50.0,
    workers: Annotated[int, typer.Option(help="Parallel worker processes.")] = 1,
    split: Annotated[str, typer.Option(help="train, test or ood")] = "train",
    skeleton: Annotated[Path | None, typer.Option(
        "--skeleton-map", "--skeleton",
        help="JSON {\"joints\": {keypoint: joint name}}: for BVH it overrides or completes "
             "the automatic mapping; joint arrays need every keypoint.")] = None,
    unit: Annotated[str | None, typer.Option(
        help="BVH unit: m, cm, mm, inch, cmu or metres per unit (default: detected from "
             "the leg length).")] = None,
    up: Annotated[str | None, typer.Option(
        help="BVH up axis: y, z, -y, -z, x or -x (default: detected from the legs).")]
    = None,
    source_fps: Annotated[float | None, typer.Option(
        help="Frame rate of joint arrays without a .json sidecar.")] = None,
    body_model: Annotated[Path | None, typer.Option(
        "--body-model", help="Folder with the SMPL-H/SMPL-X model (--format amass).")] = None,
    balance: Annotated[bool, typer.Option(
        "--balance-filter/--no-balance-filter",
        help="Shift each kept clip's pelvis (feet held) so that the centre of pressure its "
             "inverse dynamics needs lies inside the soles on the floor.")] = BALANCE_FILTER,
    ballistic: Annotated[bool, typer.Option(
        "--ballistic-flights/--no-ballistic-flights",
        help="Shift each kept clip's body (feet held where one is down) so that its centre "
             "of mass falls freely wherever no foot is labelled down (higher jumps from "
             "deeper crouches; alone, its paired hour tracked no more clips).")]
    = BALLISTIC_FLIGHTS,
    froude: Annotated[bool, typer.Option(
        "--froude-time/--no-froude-time",
        help="Scale time by the square root of the body scale, as lengths are scaled, so "
             "that a jump falls at g (clips ≈ 13 % shorter for the G1; with "
             "--ballistic-flights 24 of 27 clips in three paired hours against 22, but "
             "2 of 9 in the demo's 20 minutes against 4 of 10).")] = FROUDE_TIME,
) -> None:
    """Retarget human MoCap onto the G1: IK, feet on the floor, feasibility filter.

    Resumable: sources already in the report or the library are skipped. Writes a preview
    PNG per clip to OUT/previews and the per-clip report to OUT/retarget_report.json.
    """
    from tqdm import tqdm

    from ams.motion.library import SPLITS
    from ams.retarget.bvh import UP_ROTATIONS, parse_unit
    from ams.retarget.run import Job, run_jobs
    from ams.retarget.sources import list_sources, require_body_model

    positive("--fps", fps)
    if source_fps is not None:
        positive("--source-fps", source_fps)
    scale = parse_unit(unit) if unit is not None else None
    if up is not None and up not in UP_ROTATIONS:
        raise AmsError(f"--up must be one of {', '.join(UP_ROTATIONS)}, got {up!r}")
    if skeleton is not None:
        from ams.retarget.skeletons import load_map

        load_map(skeleton, partial=fmt == "bvh")  # a bad map fails before any work
    if workers < 1:
        raise AmsError(f"--workers must be ≥ 1, got {workers}")
    if split not in SPLITS:
        raise AmsError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    if out.exists() and not out.is_dir():
        raise AmsError(f"{out}: is a file, not a library folder")
    if fmt == "amass":
        require_body_model(body_model)
    paths = list_sources(sources, fmt)
    jobs = [Job(p.resolve(), fmt, robot, fps, out.resolve(), skeleton, scale, source_fps,
                body_model, up, balance, ballistic, froude) for p in paths]
    with tqdm(total=len(jobs), desc="retarget", unit="clip", file=sys.stderr,
              disable=not sys.stderr.isatty()) as bar:
        def done(row: dict, messages: list[str]) -> None:
            for line in messages:
                err.print(f"warning: {line}", highlight=False, soft_wrap=True)
            bar.update(1)

        rows = run_jobs(jobs, out, workers, split, done)
    table = Table("clip", "frames", "kept", "status", "reason", "read as", title=str(out))
    for job in jobs:
        row = rows[str(job.path)]
        conv = row.get("conventions")
        read_as = (f"{conv['skeleton']}, {conv['unit']}, up {conv['up']}" if conv else "")
        table.add_row(row["name"], str(row["frames_in"]), str(row["frames_kept"]),
                      row["status"], row["reason"], read_as)
    console.print(table)
    errors = [rows[str(j.path)] for j in jobs if rows[str(j.path)]["status"] == "error"]
    if errors and len(errors) == len(jobs):
        raise AmsError(errors[0]["reason"].removeprefix("error: "))


@bench_app.command("retarget")
def bench_retarget(
    frames: Annotated[int, typer.Option(help="Frames of CMU 01_01 at --fps.")] = 500,
    fps: Annotated[float, typer.Option(help="Retargeting frame rate.")] = 50.0,
    robot: RobotOpt = DEFAULT_ROBOT,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """IK frames/s per core and end-effector error, warm start vs a cold-start baseline."""
    from ams.retarget.bench import bench_retarget as run_bench

    result = run_bench(frames=frames, fps=fps, robot=robot)
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        console.print(f"{key}: {value}")
