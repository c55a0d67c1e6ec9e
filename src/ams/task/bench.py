"""`ams bench sim`: the tracking task's speed against bare physics in the same run.

Both sides step the same model on the same threads; short rounds alternate so a busy machine
slows both alike. The task side includes observations, rewards, terminations and resets; by
default its torch maths is compiled, as in training, and the compile is timed apart as
warm-up.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from ams.robot import Robot, load_robot
from ams.robot.g1 import DEFAULT_ROBOT
from ams.sim import MujocoCpuBackend
from ams.sim.mujoco_warp import MujocoWarpBackend
from ams.task.config import Runtime, task_preset
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference

GOAL_RATIO = 0.7
GOAL_TASK_STEPS_PER_S = 4000


Backend = MujocoCpuBackend | MujocoWarpBackend  # those with a bare_physics_step


def bare_twin(backend: Backend, robot: Robot, num_envs: int, decimation: int) -> Backend:
    """A second backend of the same kind, size and threads or device: the baseline."""
    if isinstance(backend, MujocoWarpBackend):
        return MujocoWarpBackend(robot, num_envs, device=str(backend.device),
                                 decimation=decimation)
    return MujocoCpuBackend(robot, num_envs, threads=backend.threads, decimation=decimation)


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work: a GPU's kernels run after their launch returns,
    so a clock read without this times the launches, not the work."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_ratio(baseline: list[float], measured: list[float]) -> float:
    """Median over rounds of baseline time / measured time: a burst of load from a
    neighbour spoils a round, not the result."""
    return round(float(np.median(np.array(baseline) / np.array(measured))), 3)


def _seconds_from(source: Backend, physics: Backend, steps: int,
                  step: Callable[[], object]) -> float:
    """Seconds for ``steps`` calls of ``step`` after ``physics`` takes ``source``'s robots
    as they stand (pose, velocity, PD targets, warm start)."""
    physics.load_state_dict(source.state_dict())
    device = physics.raw[0].device
    synchronize(device)
    tick = time.perf_counter()
    for _ in range(steps):
        step()
    synchronize(device)
    return time.perf_counter() - tick


def bare_physics_seconds(source: Backend, physics: Backend, steps: int) -> float:
    """Seconds for ``steps`` bare physics steps of ``physics`` from ``source``'s robots: the
    baseline round of every benchmark here, on the same physical situations as the side it
    is compared to."""
    return _seconds_from(source, physics, steps, physics.bare_physics_step)


def backend_step_seconds(source: Backend, physics: Backend, steps: int) -> float:
    """Seconds for ``steps`` whole backend steps of ``physics`` (the substeps, then the
    kinematics the task reads and the copies into its buffers) from ``source``'s robots,
    back to back: the loop's physics without the loop's other work between the steps."""
    return _seconds_from(source, physics, steps, physics.step)


def replayed_physics_seconds(physics: MujocoCpuBackend, inputs: list[np.ndarray]) -> float:
    """Seconds of bare ``mj_step`` × decimation for the steps a rollout took, each from the
    robots' recorded states (``MujocoCpuBackend.recorded``: PD targets, warm start and
    resets as the rollout had them), so it is the same physics as the rollout's, without
    its other work; ``physics`` is put back as it was."""
    saved = physics.state_dict()
    total = 0.0
    for states in inputs:
        physics.set_integration_states(states)
        tick = time.perf_counter()
        physics.bare_physics_step()
        total += time.perf_counter() - tick
    physics.load_state_dict(saved)
    return total


def _op_cost_us(before: Callable[[], object], samples: int = 40) -> float:
    """Median time of one tiny torch op right after ``before()``. Back to back it shows the
    op's own cost; right after the physics, what the task's first ops pay on this machine
    before its caches are warm again (on the 2-core Firecracker VM, ~50× the warm cost)."""
    x = torch.zeros(64, 23)
    times = []
    for _ in range(samples):
        before()
        tick = time.perf_counter()
        x.add(1.0)
        times.append(time.perf_counter() - tick)
    return round(float(np.median(times)) * 1e6, 1)


def bench_sim(robot_name: str = DEFAULT_ROBOT, num_envs: int = 64, seconds: float = 10.0,
              threads: int | None = None, preset: str = "ams", steps_per_round: int = 25,
              compile_task: bool = True, backend_kind: str = "cpu", device: str = "cpu"
              ) -> dict:
    """Alternate rounds of ``steps_per_round`` bare physics steps and as many task steps,
    both from the same robot states, until ``seconds`` have passed. The ratio is the
    median over rounds of physics time / task time: a burst of load from a neighbour on a
    shared machine spoils a round, not the result. The rates pool all rounds.
    ``warm_op_us`` and ``op_after_physics_us`` probe the machine: a tiny torch op back to
    back, and right after a physics step."""
    torch.set_num_threads(1)  # MuJoCo's threads own the cores; torch ops are tiny here
    robot = load_robot(robot_name)
    cfg = task_preset(preset)
    env = TrackingEnv(cfg, robot, [standing_reference(robot, seconds=20.0)], num_envs, seed=0,
                      runtime=Runtime(compile=compile_task, threads=threads,
                                      backend=backend_kind, device=device))
    backend = env.backend
    assert isinstance(backend, MujocoCpuBackend | MujocoWarpBackend)
    # Bare physics of the same kind on its own data (same model, same threads or device),
    # started each round from the task's robots as they stand (pose, velocity, PD targets,
    # warm start), so both sides step the same physical situations.
    physics = bare_twin(backend, robot, num_envs, cfg.decimation)
    actions = torch.zeros(num_envs, robot.num_dof, device=env.device)
    start = time.perf_counter()
    for _ in range(3):  # compiles (when asked) and warms up
        env.step(actions)
    warmup_s = time.perf_counter() - start
    env.reset()
    task_times: list[float] = []
    physics_times: list[float] = []
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline or len(task_times) < 3:
        physics_times.append(bare_physics_seconds(backend, physics, steps_per_round))
        synchronize(env.device)
        tick = time.perf_counter()
        for _ in range(steps_per_round):
            env.step(actions)
        synchronize(env.device)
        task_times.append(time.perf_counter() - tick)
    warm_op_us = _op_cost_us(lambda: None)
    op_after_physics_us = _op_cost_us(physics.bare_physics_step)
    env.close()
    physics.close()
    steps = len(task_times) * steps_per_round * num_envs
    task_rate = steps / sum(task_times)
    physics_rate = steps / sum(physics_times)
    return {
        "robot": robot_name, "num_envs": num_envs, "backend": backend_kind,
        "device": str(env.device),
        "threads": getattr(backend, "threads", 1),
        "seconds": seconds, "preset": preset, "compiled": compile_task,
        "warmup_s": round(warmup_s, 1), "rounds": len(task_times),
        "task_env_steps_per_s": round(task_rate, 1),
        "physics_env_steps_per_s": round(physics_rate, 1),
        "ratio": median_ratio(physics_times, task_times),
        "warm_op_us": warm_op_us, "op_after_physics_us": op_after_physics_us,
        "goal_ratio": GOAL_RATIO, "goal_task_env_steps_per_s": GOAL_TASK_STEPS_PER_S,
    }
