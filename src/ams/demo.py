"""The main job at laptop scale, end to end: synthetic balance clips, retargeted real MoCap,
a library with a held-out split, a short teacher, its evaluation and a Markdown report."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from ams.assets import HOLOSOMA_RETARGETING, require
from ams.atomic import write_text_atomic
from ams.errors import AmsError
from ams.motion.library import Library
from ams.motion.validate import check_clip
from ams.robot.g1 import DEFAULT_ROBOT

COMPILE_MIN_MINUTES = 2.0  # shorter trainings do not repay torch.compile's one-off cost


def build_library(lib_dir: Path, robot: str, synth_train: int, synth_test: int,
                  workers: int, log: Callable[[str], None]) -> Library:
    """Synthetic (Algorithm 1) + retargeted CMU clips for training; held out: synthetic
    clips of another seed and retargeted OMOMO box-carrying clips."""
    from ams.assets import cmu_bvh
    from ams.retarget.run import Job, run_jobs
    from ams.synth.generate import run_synth

    log(f"synth: {synth_train} training and {synth_test} held-out balance clips")
    run_synth(lib_dir, synth_train, robot, seed=0, workers=workers)
    run_synth(lib_dir, synth_test, robot, seed=1, workers=workers, split="test")
    log("retarget: CMU 01_01 and 01_03 (train), OMOMO box carrying (test)")
    out = lib_dir.resolve()
    run_jobs([Job(cmu_bvh(n).resolve(), "bvh", robot, 50.0, out) for n in ("01_01", "01_03")],
             lib_dir, workers)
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


def run_demo(out: Path, robot: str = DEFAULT_ROBOT, train_minutes: float = 8.0,
             num_envs: int = 64, synth_train: int = 8, synth_test: int = 2, workers: int = 2,
             log: Callable[[str], None] = print) -> Path:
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
                                       checkpoint=checkpoint)
    chosen = (f"the checkpoint of iteration {best['iteration']}, the best frame-0 evaluation "
              f"on the training clips during training" if best else "the last checkpoint")
    tables = {s: render(table_rows([out / f"eval_{s}"]))["md"] for s in evals}
    per_clip, tracked = _per_clip(out, library, tuple(evals))
    verdict = (f"Tracked end to end from frame 0: {', '.join(tracked)}." if tracked else
               "No clip is tracked end to end from frame 0 yet.")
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
        "## Per clip", "", verdict, "", per_clip, "",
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
