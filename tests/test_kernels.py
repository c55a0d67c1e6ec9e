"""The step kernels called directly, on the spec of a real environment: what each promises
about the rows it changes and the rows it leaves alone."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ams.task import kernels
from ams.task.config import task_preset
from ams.task.env import TrackingEnv

from .conftest import standing_clip


@pytest.fixture(scope="module")
def env(g1_23):
    cfg = task_preset("ams")
    cfg.randomization = dataclasses.replace(cfg.randomization, enabled=True,
                                            action_delay_steps=(0, 2))
    cfg.command = dataclasses.replace(cfg.command, action_offset="reference")
    clips = [standing_clip(g1_23, frames=40, name="a"),
             standing_clip(g1_23, frames=30, name="b", lift=torch.linspace(0, 0.05, 30).numpy())]
    env = TrackingEnv(cfg, g1_23, clips, num_envs=3, seed=0)
    yield env
    env.close()


def test_joint_targets_clip_delay_and_offset_the_actions(env):
    spec = env.spec
    n, j = env.num_envs, env.num_actions
    queue = torch.zeros_like(env.action_queue)
    delay = torch.tensor([0, 1, 2])
    offset = torch.full((n, j), 0.01)
    motion, frame = torch.tensor([0, 1, 1]), torch.tensor([3, 4, 5])
    sent = []
    for step in range(3):
        actions = torch.full((n, j), float(step + 1))
        actions[0, 0] = 1e3  # beyond the clip
        targets, clipped, queue = kernels.joint_targets(spec, actions, queue, delay, offset,
                                                        motion, frame)
        sent.append(clipped)
    assert clipped[0, 0] == spec.cfg.command.action_clip
    base = kernels.action_base(spec, motion, frame) + offset
    for env_id, d in enumerate(delay.tolist()):  # each env applies the action of d steps ago
        applied = sent[2 - d][env_id]
        torch.testing.assert_close(targets[env_id], base[env_id] + spec.action_scale * applied)


def test_restart_resets_only_the_fresh_rows(env):
    spec = env.spec
    n, j = env.num_envs, env.num_actions
    fresh = torch.tensor([True, False, True])
    motion, frame = torch.tensor([1, 1, 1]), torch.tensor([7, 8, 9])
    new_motion, new_frame = torch.tensor([0, 0, 1]), torch.tensor([2, 3, 4])
    actions, last = torch.ones(n, j), 2 * torch.ones(n, j)
    queue = torch.ones_like(env.action_queue)
    error_sum, error_max = torch.ones(n), torch.ones(n)
    half = torch.full((n, 2 + j), 0.5)  # uniform 0.5 ↦ zero noise
    qpos, qvel, m, f, a, la, q, es, em = kernels.restart(
        spec, fresh, new_motion, new_frame, half, motion, frame, actions, last, queue,
        error_sum, error_max)
    assert m.tolist() == [0, 1, 1] and f.tolist() == [2, 8, 4]
    for row, kept in enumerate((~fresh).tolist()):
        expected = 1.0 if kept else 0.0
        assert torch.all(a[row] == expected) and torch.all(q[:, row] == expected)
        assert torch.all(la[row] == 2 * expected) and es[row] == expected == em[row]
    i = spec.bank.flat_index(new_motion, new_frame)
    torch.testing.assert_close(qpos[:, :3].float(), spec.bank.root_pos_w[i])
    torch.testing.assert_close(qpos[:, 7:].float(), spec.bank.joint_pos[i])
    assert qvel.shape == (n, 6 + j)


def test_evaluate_times_out_at_the_clips_last_frame(env):
    spec = env.spec
    n, j = env.num_envs, env.num_actions
    last = spec.bank.lengths - 2  # the step from here reaches each clip's final frame
    motion = torch.tensor([0, 1, 1])
    frame = torch.stack([last[0], last[1], last[1] - 5])
    env.reset_to(torch.arange(n), motion, frame)
    out = kernels.evaluate(
        spec, env.backend.raw, motion, frame, torch.zeros(n, dtype=torch.long),
        torch.zeros(n, j), torch.zeros(n, j), env.action_queue, env.adaptive.sigma,
        torch.ones(()), torch.zeros(n), torch.zeros(n), torch.zeros(n, dtype=torch.long),
        env.adaptive.start_probs, env.adaptive.start_bin_frames, torch.full((n, 4 + j), 0.5))
    assert out.time_out.tolist() == [True, True, False]
    assert not out.terminated.any()
    assert out.dones.tolist() == [True, True, False]
    assert out.episode_step.tolist() == [0, 0, 1]
    assert torch.isfinite(out.rewards).all() and out.finished[:, 0].tolist() == [0, 1, 1]
