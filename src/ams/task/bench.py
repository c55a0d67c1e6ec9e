"""`ams bench sim`: the tracking task's speed against bare physics in the same run.

Both sides step the same model on the same thread pool; rounds alternate so a busy machine
slows both alike. The task side includes observations, rewards, terminations and resets; by
default its torch maths is compiled, as in training, and the compile is timed apart as
warm-up.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ams.robot import load_robot
from ams.task.config import task_preset
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference

GOAL_RATIO = 0.7
GOAL_TASK_STEPS_PER_S = 4000


def bench_sim(robot_name: str = "g1_23dof", num_envs: int = 64, seconds: float = 10.0,
              threads: int | None = None, preset: str = "ams", rounds: int = 5,
              compile_task: bool = True) -> dict:
    torch.set_num_threads(1)  # MuJoCo's threads own the cores; torch ops are tiny here
    robot = load_robot(robot_name)
    cfg = task_preset(preset, threads=threads, compile=compile_task)
    env = TrackingEnv(cfg, robot, [standing_reference(robot, seconds=20.0)], num_envs, seed=0)
    backend = env.backend
    keyframe = np.tile(robot.model.key("default").qpos, (num_envs, 1))
    still = np.zeros((num_envs, robot.model.nv))
    actions = torch.zeros(num_envs, robot.num_dof)
    start = time.perf_counter()
    for _ in range(3):  # compiles (when asked) and warms up
        env.step(actions)
    warmup_s = time.perf_counter() - start
    env.reset()
    per_round = seconds / (2 * rounds)
    task_steps = physics_steps = 0
    task_time = physics_time = 0.0
    for _ in range(rounds):
        start = time.perf_counter()
        while time.perf_counter() - start < per_round:
            env.step(actions)
            task_steps += num_envs
        task_time += time.perf_counter() - start
        backend.reset(np.arange(num_envs), keyframe, still)
        elapsed = 0.0
        while elapsed < per_round:
            for _ in range(50):  # 1 s of simulated time, then stand the robots up again
                tick = time.perf_counter()
                backend.bare_physics_step()
                elapsed += time.perf_counter() - tick
                physics_steps += num_envs
            backend.reset(np.arange(num_envs), keyframe, still)
        physics_time += elapsed
        env.reset()
    env.close()
    task_rate = task_steps / task_time
    physics_rate = physics_steps / physics_time
    return {
        "robot": robot_name, "num_envs": num_envs, "threads": backend.threads,
        "seconds": seconds, "preset": preset, "compiled": compile_task,
        "warmup_s": round(warmup_s, 1),
        "task_env_steps_per_s": round(task_rate, 1),
        "physics_env_steps_per_s": round(physics_rate, 1),
        "ratio": round(task_rate / physics_rate, 3),
        "goal_ratio": GOAL_RATIO, "goal_task_env_steps_per_s": GOAL_TASK_STEPS_PER_S,
    }
