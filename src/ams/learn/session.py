"""Start or resume a teacher or student run from a run folder (what the CLI calls)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ams.errors import AmsError
from ams.learn.config import (
    DISTILL_FIELDS,
    TrainConfig,
    apply_overrides,
    config_from_run,
    to_dict,
    train_config,
)
from ams.learn.distill import Distiller
from ams.learn.rundir import RunDir
from ams.learn.train import Trainer, load_library_clips


def _limits(cfg: TrainConfig, max_iterations: int | None, time_limit: float | None
            ) -> TrainConfig:
    return dataclasses.replace(
        cfg, max_iterations=max_iterations or cfg.max_iterations,
        time_limit_min=time_limit if time_limit is not None else cfg.time_limit_min)


def new_teacher(preset: str, motions: Path, out: Path, budget: str = "laptop",
                **overrides) -> Trainer:
    run = RunDir(out)
    if (out / "config.json").exists():
        raise AmsError(f"{out} already holds a run; use --resume {out} to continue it")
    cfg = train_config(preset, budget, **overrides)
    trainer = Trainer(cfg, load_library_clips(motions), out)
    run.write_config({"kind": "teacher", "motions": str(motions.resolve()),
                      "train": to_dict(cfg)})
    return trainer


def new_student(teacher_run: Path, out: Path, motions: Path | None = None,
                teacher_checkpoint: str = "latest", settings: list[str] | None = None,
                **overrides) -> Distiller:
    """``teacher_checkpoint``: latest, best (the teacher's best frame-0 evaluation) or an
    iteration with a periodic checkpoint; the student's resume uses the same file.
    ``settings``: ``KEY=VALUE`` on top of the teacher's config (``ams distill --set``)."""
    teacher = RunDir(teacher_run)
    meta = teacher.read_config()
    if meta.get("kind") != "teacher":
        raise AmsError(f"{teacher_run}: not a teacher run")
    if (out / "config.json").exists():
        raise AmsError(f"{out} already holds a run; use --resume {out} to continue it")
    teacher_cfg = config_from_run(meta, teacher_run)
    motions = motions or Path(meta["motions"])
    # DAgger labels states under the task's own terminations: no curriculum for the student.
    # DAgger's own settings are today's: a teacher's config.json records the defaults of
    # its day, which it never used.
    today = TrainConfig()
    cfg = dataclasses.replace(teacher_cfg, termination_curriculum=None, assist_curriculum=None,
                              task=dataclasses.replace(teacher_cfg.task, assist=None),
                              **{k: getattr(today, k) for k in DISTILL_FIELDS},
                              **{k: v for k, v in overrides.items() if v is not None})
    cfg = apply_overrides(cfg, settings) if settings else cfg
    checkpoint = teacher.checkpoint_path(teacher_checkpoint)
    state = teacher.load_checkpoint(checkpoint)
    student = Distiller(cfg, teacher_cfg, state, load_library_clips(motions), out)
    RunDir(out).write_config({"kind": "student", "motions": str(motions.resolve()),
                              "teacher_run": str(teacher_run.resolve()), "train": to_dict(cfg),
                              "teacher_train": meta["train"],
                              "teacher_checkpoint": teacher_checkpoint,
                              "teacher_iteration": int(state["iteration"])})
    return student


def resume(run_path: Path, max_iterations: int | None = None,
           time_limit: float | None = None) -> Trainer:
    """Continue a teacher or student run exactly where its last checkpoint left it."""
    run = RunDir(run_path)
    meta = run.read_config()
    cfg = _limits(config_from_run(meta, run_path), max_iterations, time_limit)
    clips = load_library_clips(Path(meta["motions"]))
    run.remove_stale_temporaries()
    # A run killed before its first checkpoint starts again from iteration 0, same config.
    state = run.load_checkpoint() if run.has_checkpoint() else None
    if meta["kind"] == "student":
        teacher_cfg = config_from_run(meta, run_path, "teacher_train")
        teacher = RunDir(meta["teacher_run"])
        which = str(meta.get("teacher_checkpoint", "latest"))
        trainer: Trainer = Distiller(cfg, teacher_cfg, teacher.load_checkpoint(
            teacher.checkpoint_path(which)), clips, run_path)
    else:
        trainer = Trainer(cfg, clips, run_path)
    if state is not None:
        trainer.load_state_dict(state)
    run.truncate_logs(trainer.iteration)  # rows of iterations that will be run again
    return trainer
