"""The MuJoCo Warp backend against the C engine: the same robots, controls and seeds give
the same motion, terminations and rewards (Warp's CPU device; on CUDA the same code)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ams.sim.mujoco_cpu import MujocoCpuBackend
from ams.sim.mujoco_warp import MujocoWarpBackend
from ams.task.config import Runtime, task_preset
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference

pytestmark = pytest.mark.slow  # compiling MJWarp's kernels for the CPU takes minutes once

# Warp computes in float32, MuJoCo's C engine in float64. While the contacts stay the same
# both agree to ~1e-6 (measured: 4e-6 after 1 step; 2e-5 to 2e-4 within the first second
# of swaying, from run to run); once a contact switches in one engine a few float32
# roundings earlier than in the other, the difference grows as it would between any two
# close starts of a contact-rich system (1e-2 after 100 steps). So: close agreement for the
# first second, the same physical outcome after two.
EXACT_STEPS, STEPS = 50, 100
EXACT_TOLERANCE = 1e-3  # rad or m
OUTCOME_TOLERANCE = 0.03  # m, bodies' world positions after 2 s


def _start(robot, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Default pose, each robot leaning a little differently, at rest."""
    qpos = np.tile(robot.model.key("default").qpos, (n, 1))
    qpos[:, robot.qpos_adr] += np.linspace(-0.05, 0.05, n)[:, None]
    return qpos, np.zeros((n, robot.model.nv))


def test_warp_steps_the_robots_as_the_c_engine_does(g1_23):
    """Also with a command latency of 1 and 2 substeps on two of the worlds."""
    n = 3
    cpu = MujocoCpuBackend(g1_23, n, threads=1)
    gpu = MujocoWarpBackend(g1_23, n, device="cpu")
    qpos, qvel = _start(g1_23, n)
    ids = np.arange(n)
    for backend in (cpu, gpu):
        backend.reset(ids, qpos, qvel)
        backend.set_command_latency(ids, np.array([0, 1, 2]))  # world 0: none
    torch.testing.assert_close(gpu.state.body_pos_w, cpu.state.body_pos_w, atol=1e-5, rtol=0)
    default = torch.tensor(g1_23.default_joint_pos, dtype=torch.float32)
    for step in range(STEPS):
        sway = 0.15 * np.sin(2 * np.pi * step / 50 + np.arange(n))[:, None]
        targets = default + torch.tensor(sway, dtype=torch.float32)
        for backend in (cpu, gpu):
            backend.set_targets(targets)
            backend.step()
        if step < EXACT_STEPS:
            assert float(np.abs(gpu.qpos - cpu.qpos).max()) < EXACT_TOLERANCE, step
        if step == EXACT_STEPS - 1:
            a, b = cpu.state, gpu.state
            torch.testing.assert_close(b.body_lin_vel_w, a.body_lin_vel_w, atol=1e-2, rtol=0)
            # The contact forces on the feet, from each engine's own constraint solve.
            feet = [g1_23.body_index(f) for f in g1_23.foot_bodies]
            torch.testing.assert_close(b.contact_force[:, feet], a.contact_force[:, feet],
                                       atol=0.05 * float(g1_23.mass_kg * 9.81), rtol=0)
    torch.testing.assert_close(gpu.state.body_pos_w, cpu.state.body_pos_w,
                               atol=OUTCOME_TOLERANCE, rtol=0)
    cpu.close()
    gpu.close()


def test_the_task_on_warp_terminates_and_rewards_as_on_the_c_engine(g1_23):
    """Same seed, same actions: the same steps end episodes, rewards agree closely."""
    cfg = task_preset("ams")
    cfg.command = dataclasses.replace(cfg.command, init_joint_noise=0.0, init_root_noise=0.0)
    clip = standing_reference(g1_23, seconds=1.0)  # short: a reset within the run
    actions = 0.5 * torch.randn(60, 3, g1_23.num_dof, generator=torch.Generator().manual_seed(4))
    traces = []
    for kind in ("cpu", "warp"):
        env = TrackingEnv(cfg, g1_23, [clip], num_envs=3, seed=2,
                          runtime=Runtime(backend=kind, threads=1))
        trace = [env.step(a)[1:3] for a in actions]
        env.close()
        traces.append(trace)
    dones = [torch.stack([d for _, d in trace]) for trace in traces]
    rewards = [torch.stack([r for r, _ in trace]) for trace in traces]
    assert dones[0].any() and torch.equal(dones[0], dones[1])
    torch.testing.assert_close(rewards[1], rewards[0], atol=5e-3, rtol=2e-2)
