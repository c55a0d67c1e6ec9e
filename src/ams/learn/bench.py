"""`ams bench train`: end-to-end PPO iterations against bare physics of the same robots.

Rounds alternate: bare ``mj_step`` × decimation for one rollout's worth of steps, started
from the training robots as they stand, then one training iteration (collection and
update) on the laptop budget's sizes. Both use the same cores in the same run, so a busy
machine slows both alike; the ratio is the median over rounds. Each iteration is split into
physics, task maths, policy (acting, storage, returns) and the PPO update, which shows where
the time beyond the physics goes.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ams.learn.config import train_config
from ams.learn.train import Trainer, load_library_clips
from ams.robot import load_robot
from ams.robot.g1 import DEFAULT_ROBOT
from ams.sim import MujocoCpuBackend
from ams.task.bench import bare_physics_seconds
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
        physics_times, iteration_times = [], []
        phases: dict[str, list[float]] = {p: [] for p in PHASES}
        for _ in range(rounds):
            physics_times.append(bare_physics_seconds(backend, physics, steps))
            logs = trainer.iterate()
            iteration_times.append(logs["Perf/iteration_s"])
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
        "physics_env_steps_per_s": round(samples / sum(physics_times), 1),
        "ratio": round(float(np.median(np.array(physics_times) / np.array(iteration_times))), 3),
        "iteration_s": round(total / rounds, 3),
        "shares": shares,
        # The physics inside the loop against the same steps bare: >1 is what the loop's
        # other work costs the engine (cold caches, waking threads).
        "physics_in_loop_factor": round(sum(phases["physics"]) / sum(physics_times), 2),
        "goal_ratio": GOAL_RATIO,
    }
