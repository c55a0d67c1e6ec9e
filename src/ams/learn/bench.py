"""`ams bench train`: end-to-end PPO iterations against bare physics of the same robots.

Each round: an untimed training iteration whose physics inputs are recorded (every robot's
state before each step: PD targets, warm start, resets), that physics replayed as bare
``mj_step`` × decimation — the baseline —, then one timed training iteration (collection
and update) on the laptop budget's sizes; beside them, bare physics from the robots as
they stand with their PD targets held (the baseline before 2026-12-25) and the backend's
whole steps back to back. All use the same cores in the same run, so a busy machine slows
them alike; each ratio is the median over rounds. Each iteration is split into
physics, task maths, policy (acting, storage, returns) and the PPO update, which shows where
the time beyond the physics goes; the policy's value estimate runs beside the physics
(learn/split_act.py), so its time is inside the physics' share, and reported apart too.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import torch

from ams.learn.config import train_config
from ams.learn.train import Trainer, load_library_clips
from ams.robot import load_robot
from ams.robot.g1 import DEFAULT_ROBOT
from ams.sim import MujocoCpuBackend
from ams.task.bench import (
    backend_step_seconds,
    bare_physics_seconds,
    median_ratio,
    replayed_physics_seconds,
)
from ams.task.motions import standing_reference

GOAL_RATIO = 0.5
PHASES = ("physics", "task", "policy", "update")


def bench_train(motions: Path | None = None, num_envs: int | None = None, rounds: int = 10,
                warmup: int = 3, robot_name: str = DEFAULT_ROBOT, compile_task: bool = True,
                mixed_precision: bool | None = None,
                settings: list[str] | None = None) -> dict:
    """Time ``rounds`` training iterations of the laptop budget after ``warmup`` ones (the
    compile and the first rollouts), each beside a bare-physics round of as many steps.
    ``motions``: a library whose train split is used; default a standing clip.
    ``mixed_precision``: the update in bfloat16 or float32 (default: the budget's);
    ``settings``: ``KEY=VALUE`` overrides, as ``ams train --set``."""
    torch.set_num_threads(1)  # as `ams train`: MuJoCo's threads own the cores
    overrides: dict[str, Any] = {"eval_interval": 0, "time_limit_min": None,
                                 "num_envs": num_envs}
    cfg = train_config("ams", "laptop", compile=compile_task, settings=settings, **overrides)
    if mixed_precision is not None:
        cfg.ppo = dataclasses.replace(cfg.ppo, mixed_precision=mixed_precision)
    robot = load_robot(robot_name)
    clips = (load_library_clips(motions) if motions
             else [standing_reference(robot, seconds=20.0)])
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, clips, Path(tmp))
        backend = trainer.env.backend
        assert isinstance(backend, MujocoCpuBackend)  # the trainer builds the CPU backend
        physics = MujocoCpuBackend(robot, cfg.num_envs, threads=backend.threads,
                                   decimation=cfg.task.decimation)
        steps = cfg.ppo.num_steps_per_env
        for _ in range(warmup):
            trainer.iterate()
        held_times, step_times, replay_times, iteration_times, beside = [], [], [], [], []
        phases: dict[str, list[float]] = {p: [] for p in PHASES}
        for _ in range(rounds):
            held_times.append(bare_physics_seconds(backend, physics, steps))
            step_times.append(backend_step_seconds(backend, physics, steps))
            backend.recorded = []  # an untimed iteration whose physics is replayed bare
            trainer.iterate()
            inputs, backend.recorded = backend.recorded, None
            replay_times.append(replayed_physics_seconds(backend, inputs))
            logs = trainer.iterate()
            iteration_times.append(logs["Perf/iteration_s"])
            beside.append(logs["Perf/policy_beside_physics_s"])
            for phase in PHASES:
                phases[phase].append(logs[f"Perf/{phase}_s"])
        physics.close()
        trainer.env.close()
    samples = rounds * steps * cfg.num_envs
    total = sum(iteration_times)
    shares = {p: round(sum(v) / total, 3) for p, v in phases.items()}
    shares["other"] = round(1.0 - sum(shares.values()), 3)
    return {
        "robot": robot_name, "motions": str(motions) if motions else "standing",
        "num_envs": cfg.num_envs, "threads": backend.threads, "steps_per_env": steps,
        "epochs": cfg.ppo.num_learning_epochs, "mini_batches": cfg.ppo.num_mini_batches,
        "symmetry": cfg.ppo.symmetry,
        "rounds": rounds, "compiled": compile_task,
        "mixed_precision": cfg.ppo.mixed_precision,
        "train_env_steps_per_s": round(samples / total, 1),
        # The baseline: the rollout's own physics (its states, PD targets and resets) bare.
        "physics_env_steps_per_s": round(samples / sum(replay_times), 1),
        "ratio": median_ratio(replay_times, iteration_times),
        # The baseline before 2026-12-25: the same robots with their PD targets held for
        # the rollout's steps, an easier solve (fewer constraint iterations).
        "physics_held_targets_env_steps_per_s": round(samples / sum(held_times), 1),
        "ratio_held_targets": median_ratio(held_times, iteration_times),
        "iteration_s": round(total / rounds, 3),
        "shares": shares,
        # The policy's work run beside the physics (inside the physics' share).
        "policy_beside_physics_share": round(sum(beside) / total, 3),
        # The physics inside the loop against the same physics bare: >1 is what the
        # backend's own work (kinematics, copies) and the loop's other work between the
        # steps (cold caches, waking threads) cost the engine.
        "physics_in_loop_factor": round(sum(phases["physics"]) / sum(replay_times), 2),
        # The backend's whole steps back to back against bare, both with held targets:
        # the backend's own part of that factor.
        "physics_step_factor": round(sum(step_times) / sum(held_times), 2),
        # The rollout's physics against held targets: what the policy's changing targets
        # and the resets add to the solve itself.
        "replayed_to_held_factor": round(sum(replay_times) / sum(held_times), 2),
        "goal_ratio": GOAL_RATIO,
    }
