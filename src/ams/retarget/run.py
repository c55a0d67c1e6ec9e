"""Batch retargeting into a motion library: parallel, resumable, one report per source.

Workers read, retarget and draw one source each; only this process writes the library and
``retarget_report.json`` (atomically, after every clip), so an interrupted run resumes by
skipping every source the report already lists.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ams.atomic import write_text_atomic
from ams.errors import AmsError
from ams.motion.clip import Clip
from ams.motion.library import Library
from ams.retarget import BALANCE_FILTER, BALLISTIC_FLIGHTS, FROUDE_TIME
from ams.retarget.skeletons import SkeletonMap, load_map
from ams.retarget.sources import HumanMotion, read_amass, read_bvh, read_joints

REPORT = "retarget_report.json"
PREVIEWS = "previews"


@dataclass(frozen=True)
class Job:
    """Everything a worker needs for one source (picklable)."""

    path: Path
    fmt: str
    robot: str
    fps: float
    out: Path
    skeleton: Path | None = None
    unit: float | None = None
    source_fps: float | None = None
    body_model: Path | None = None
    up: str | None = None
    balance: bool = BALANCE_FILTER  # the dynamics filter on each kept clip
    ballistic: bool = BALLISTIC_FLIGHTS  # free-fall flights on each kept clip
    froude: bool = FROUDE_TIME  # time scaled by √(body scale)


def read_source(job: Job) -> HumanMotion:
    if job.fmt == "bvh":  # a partial map completes the automatic one
        partial = load_map(job.skeleton, partial=True) if job.skeleton else None
        return read_bvh(job.path, job.unit, partial, job.up)
    if job.fmt == "joints":
        return read_joints(job.path, job.source_fps)
    return read_amass(job.path, job.body_model)


def run_job(job: Job) -> tuple[dict, list[Clip], list[str]]:
    """Retarget one source; user errors become a rejected row, not a crash."""
    from ams.retarget.pipeline import retarget_motion
    from ams.retarget.plot import save_preview
    from ams.robot import load_robot

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            human = read_source(job)
            skeleton: SkeletonMap | None = (load_map(job.skeleton)
                                            if job.skeleton and job.fmt != "bvh" else None)
            result = retarget_motion(human, load_robot(job.robot), job.fps, skeleton,
                                     balance=job.balance, ballistic=job.ballistic,
                                     froude=job.froude)
        except AmsError as exc:
            return ({"name": job.path.stem, "source": str(job.path), "frames_in": 0,
                     "frames_kept": 0, "status": "error", "reason": f"error: {exc}",
                     "clips": []},
                    [], [str(w.message) for w in caught])
    summary = result.summary()
    if human.conventions:
        summary["conventions"] = human.conventions
    # What `ams motion check` would reject never reaches the library.
    from ams.motion.validate import check_clip

    invalid = {c.name: problems for c in result.clips if (problems := check_clip(c))}
    if invalid:
        summary["invalid"] = invalid
        summary["clips"] = [n for n in summary["clips"] if n not in invalid]
        result.clips = [c for c in result.clips if c.name not in invalid]
    keep = result.report.kept_mask
    if keep.any():
        from ams.retarget.ik import ik_model

        preview = job.out / PREVIEWS / f"{result.name}.png"
        save_preview(preview, ik_model(load_robot(job.robot)), result.targets.points[keep],
                     result.qpos[keep], f"{result.name}: {result.report.reason()}",
                     labels=np.flatnonzero(keep))
        summary["preview"] = str(preview.relative_to(job.out))
    return summary, result.clips, [str(w.message) for w in caught]


def load_report(out: Path) -> dict[str, dict]:
    path = out / REPORT
    if not path.exists():
        return {}
    try:
        return {row["source"]: row for row in json.loads(path.read_text())["clips"]}
    except (ValueError, KeyError, TypeError) as exc:
        raise AmsError(f"{path}: not a retarget report ({exc})") from None


def pending_jobs(jobs: list[Job], out: Path) -> tuple[list[Job], dict[str, dict]]:
    """Jobs whose source is neither in the report (errors aside) nor in the library."""
    stems = [j.path.stem for j in jobs]
    dupes = sorted({s for s in stems if stems.count(s) > 1})
    if dupes:
        raise AmsError(f"several sources are named {', '.join(dupes)}; clip names must be "
                       "unique, rename or retarget them separately")
    done = load_report(out)
    names = {n.split("_part")[0] for n in Library(out).entries}
    todo = [j for j in jobs if done.get(str(j.path), {}).get("status", "error") == "error"
            and j.path.stem not in names]
    return todo, done


def run_jobs(jobs: list[Job], out: Path, workers: int = 1, split: str = "train",
             on_done: Callable[[dict, list[str]], None] | None = None) -> dict[str, dict]:
    """Retarget ``jobs`` into the library at ``out``; return the report rows by source."""
    todo, rows = pending_jobs(jobs, out)
    library = Library(out)
    # Until one source of this run succeeds nothing is written: a run whose every source
    # fails leaves the output folder as it was (errors are retried on the next run anyway).
    wrote = False
    for summary, clips, messages in _results(todo, workers):
        for clip in clips:
            library.add(clip, split)
        if clips:
            library.save()
        rows[summary["source"]] = summary
        wrote = wrote or summary["status"] != "error"
        if wrote:
            write_text_atomic(out / REPORT, json.dumps({"clips": list(rows.values())},
                                                       indent=1))
        if on_done:
            on_done(summary, messages)
    if wrote and not (out / "manifest.json").exists():
        library.save()
    return rows


def _results(jobs: list[Job], workers: int) -> Iterator[tuple[dict, list[Clip], list[str]]]:
    if workers <= 1 or len(jobs) <= 1:
        yield from map(run_job, jobs)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        yield from pool.map(run_job, jobs)
