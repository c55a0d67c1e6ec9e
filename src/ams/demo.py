"""The main job at laptop scale, end to end: synthetic balance clips, retargeted real MoCap,
a library with a held-out split, a short teacher, its evaluation and a Markdown report."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from ams.assets import HOLOSOMA_RETARGETING, require
from ams.atomic import write_text_atomic
from ams.errors import AmsError
from ams.robot.g1 import DEFAULT_ROBOT

if TYPE_CHECKING:  # the `ams` command imports this module for its defaults: keep it light
    from ams.motion.library import Library

COMPILE_MIN_MINUTES = 2.0  # shorter trainings do not repay torch.compile's one-off cost
# Milestone 1 of the learning issue: two synthetic clips mastered in ~20 minutes at the
# laptop budget's 128 environments (an easy one from ~7 minutes on).
DEMO_TRAIN_MINUTES = 20.0
DEMO_NUM_ENVS = 128


# The laptop demo trains on a few clips, so that 20 CPU-minutes can master some of them:
# CMU 01_03 (walking, turning; retargeted into short feasible pieces) beside the synthetic
# balance clips. CMU 01_01 (forward jumps, a 20 s piece) and OMOMO are held out.
MOCAP_TRAIN = ("01_03",)
MOCAP_TEST = ("01_01",)


def build_library(lib_dir: Path, robot: str, synth_train: int, synth_test: int,
                  workers: int, log: Callable[[str], None]) -> Library:
    """Synthetic (Algorithm 1) + retargeted CMU clips for training; held out: synthetic
    clips of another seed and retargeted CMU jumps and OMOMO box-carrying clips."""
    from ams.assets import cmu_bvh
    from ams.motion.library import Library
    from ams.motion.validate import check_clip
    from ams.retarget.run import Job, run_jobs
    from ams.synth.generate import run_synth

    log(f"synth: {synth_train} training and {synth_test} held-out balance clips")
    run_synth(lib_dir, synth_train, robot, seed=0, workers=workers)
    run_synth(lib_dir, synth_test, robot, seed=1, workers=workers, split="test")
    log(f"retarget: CMU {', '.join(MOCAP_TRAIN)} (train); CMU {', '.join(MOCAP_TEST)} and "
        "OMOMO box carrying (test)")
    out = lib_dir.resolve()
    for names, split in ((MOCAP_TRAIN, "train"), (MOCAP_TEST, "test")):
        run_jobs([Job(cmu_bvh(n).resolve(), "bvh", robot, 50.0, out) for n in names],
                 lib_dir, workers, split=split)
    omomo = sorted((require(HOLOSOMA_RETARGETING) / "OMOMO_new").glob("*.pt"))
    run_jobs([Job(p.resolve(), "joints", robot, 50.0, out) for p in omomo], lib_dir, workers,
             split="test")
    library = Library.open(lib_dir)
    from ams.synth.config import SynthConfig
    from ams.synth.sheet import contact_sheet

    synthetic = [n for n, e in library.entries.items() if e.source == "synthetic"][:4]
    contact_sheet([library.load(n) for n in synthetic], lib_dir / "contact_sheet.png",
                  SynthConfig())
    bad = {n: p for n in library.entries if (p := check_clip(library.load(n)))}
    if bad:
        raise AmsError(f"demo library has invalid clips: {bad}")
    return library


def _library_table(library: Library) -> str:
    lines = ["| source | split | clips | seconds |", "|---|---|---|---|"]
    for source, split, count, seconds in library.summary():
        lines.append(f"| {source} | {split} | {count} | {seconds:.1f} |")
    return "\n".join(lines)


def _per_clip(out: Path, library: Library, splits: tuple[str, ...]) -> tuple[str, list[str]]:
    """A table of every evaluated clip (frames tracked before the paper's failure rule, of
    the clip's frames) and the names of the clips tracked end to end."""
    import csv

    lines = ["| clip | split | source | tracked end to end | frames tracked | g-MPJPE mm |",
             "|---|---|---|---|---|---|"]
    tracked = []
    for split in splits:
        with open(out / f"eval_{split}" / "per_motion.csv", newline="") as handle:
            for row in csv.DictReader(handle):
                success = row["success"] == "True"
                tracked += [row["name"]] if success else []
                total = library.entries[row["name"]].frames - 1  # steps 1..T-1 are judged
                lines.append(f"| {row['name']} | {split} | {row['source']} | "
                             f"{'yes' if success else 'no'} | {row['frames']} of {total} | "
                             f"{float(row['g_mpjpe_mm']):.0f} |")
    return "\n".join(lines), tracked


def _video(out: Path, tracked: list[str], log: Callable[[str], None]) -> str:
    """A short MP4 of the first clip tracked end to end (its rollout beside the reference
    ghost), or a line saying why there is none."""
    from ams.view.content import load_content
    from ams.view.render import render_video

    if not tracked:
        return ""
    content = load_content(out / "eval_train")
    seconds = min(VIDEO_SECONDS, next(t.seconds for t in content.tracks if t.name == tracked[0]))
    try:
        render_video(content, out / "tracked.mp4", tracked[0], width=480, height=360,
                     seconds=seconds)
    except AmsError as exc:  # no offscreen OpenGL on this machine
        log(f"render: skipped ({exc})")
        return f"(No video: {exc})"
    return (f"Video: [`tracked.mp4`](tracked.mp4), {seconds:.1f} s of `{tracked[0]}` "
            "(the policy's robot, the reference as a blue ghost).")


VIDEO_SECONDS = 4.0


def run_demo(out: Path, robot: str = DEFAULT_ROBOT, train_minutes: float = DEMO_TRAIN_MINUTES,
             num_envs: int = DEMO_NUM_ENVS, synth_train: int = 3, synth_test: int = 2,
             workers: int = 2, log: Callable[[str], None] = print) -> Path:
    """Everything the pipeline can do, at laptop scale; returns the report's path."""
    from ams.evaluate.curve import FrameZeroEvaluator
    from ams.evaluate.run import evaluate_policy
    from ams.evaluate.table import render, table_rows
    from ams.learn import session
    from ams.learn.rundir import RunDir
    from ams.robot import load_robot

    info = load_robot(robot).info()
    library = build_library(out / "library", robot, synth_train, synth_test, workers, log)
    run = out / "runs" / "teacher"
    if (run / "config.json").exists():
        trainer = session.resume(run, time_limit=train_minutes)
    else:
        trainer = session.new_teacher("ams", out / "library", run, "laptop",
                                      num_envs=num_envs, time_limit_min=train_minutes,
                                      max_iterations=100_000,
                                      compile=train_minutes >= COMPILE_MIN_MINUTES)
    log(f"train: PPO teacher (preset ams) for {train_minutes:g} min")
    reason = trainer.train(lambda it, logs: log(f"  iteration {it}: reward "
                                                f"{logs.get('Reward/total', 0):.3f}")
                           if it % 25 == 0 else None,
                           FrameZeroEvaluator(trainer.cfg.task, trainer.clips))
    iterations = trainer.iteration
    log("eval: training clips and held-out clips")
    # The run's best frame-0 evaluation on the training clips, when it logged one: model
    # selection on training data only; the held-out clips judge it as they judge any policy.
    best = RunDir(run).best_score()
    checkpoint = "best" if best else "latest"
    evals = {}
    for split in ("train", "test"):
        evals[split] = evaluate_policy(run, out / "library", out / f"eval_{split}", split=split,
                                       checkpoint=checkpoint, save_rollouts=True)
    chosen = (f"the checkpoint of iteration {best['iteration']}, the best frame-0 evaluation "
              f"on the training clips during training" if best else "the last checkpoint")
    tables = {s: render(table_rows([out / f"eval_{s}"]))["md"] for s in evals}
    per_clip, tracked = _per_clip(out, library, tuple(evals))
    verdict = (f"Tracked end to end from frame 0: {', '.join(tracked)}." if tracked else
               "No clip is tracked end to end from frame 0 yet.")
    video = _video(out, [n for n in tracked if library.entries[n].split == "train"], log)
    report = [
        "# AMS demo report", "",
        f"Robot `{info['robot']}`: {info['num_dof']} DoF, {info['mass_kg']:.2f} kg, scene "
        f"`{info['mjcf_path']}`.", "",
        "## Library", "", _library_table(library), "",
        "Synthetic clips come from Algorithm 1 (`ams synth`), MoCap clips from retargeting "
        "real CMU BVH and OMOMO joint arrays (`ams retarget`).", "",
        "![contact sheet](library/contact_sheet.png)" if (out / "library" /
                                                          "contact_sheet.png").exists() else "",
        "## Training", "",
        f"PPO teacher, preset `ams`, {num_envs} environments, {iterations} iterations "
        f"({reason}).", "", "![training curves](runs/teacher/training_curves.png)", "",
        "![sampling probabilities](runs/teacher/sampling_probabilities.png)", "",
        "## Evaluation (paper metrics, Table I layout)", "",
        f"Policy evaluated: {chosen}.", "",
        "Training clips:", "", tables["train"], "", "Held-out clips:", "", tables["test"], "",
        "## Per clip", "", verdict, "", video, "", per_clip, "",
        "Watch any of them: `ams view " + str(out / "eval_train") + "` (a browser page).", "",
        "![per-motion errors](eval_train/per_motion_errors.png)", "",
        "Per-motion numbers: `eval_train/per_motion.csv`, `eval_test/per_motion.csv`.",
        "A short laptop run is a smoke test of the whole pipeline, not the paper's result.", "",
    ]
    path = out / "report.md"
    write_text_atomic(path, "\n".join(report))
    write_text_atomic(out / "summary.json", json.dumps(
        {"iterations": iterations, "stopped": reason, "tracked_end_to_end": tracked,
         "checkpoint": checkpoint, "checkpoint_iteration": evals["train"]["iteration"],
         "eval": {s: e["groups"] for s, e in evals.items()}}, indent=1) + "\n")
    return path
