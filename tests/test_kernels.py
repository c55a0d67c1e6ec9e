"""The step kernels called directly, on the spec of a real environment: what each promises
about the rows it changes and the rows it leaves alone."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ams.task import kernels
from ams.task.config import task_preset
from ams.task.env import TrackingEnv
from ams.task.episode import EpisodeState

from .conftest import lopsided_clip, standing_clip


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


def _episode(env, motion, frame, fill: float = 0.0) -> EpisodeState:
    episode = EpisodeState.zeros(env.num_envs, env.num_actions, env.episode.action_queue.shape[0],
                                 env.cfg.observations.history)
    for name in ("actions", "action_queue", "error_sum", "error_max"):
        getattr(episode, name).fill_(fill)
    episode.last_actions.fill_(2 * fill)
    episode.motion, episode.frame = motion, frame
    return episode


def test_joint_targets_clip_delay_and_offset_the_actions(env):
    spec = env.spec
    n, j = env.num_envs, env.num_actions
    delay = torch.tensor([0, 1, 2])
    offset = torch.full((n, j), 0.01)
    motion, frame = torch.tensor([0, 1, 1]), torch.tensor([3, 4, 5])
    episode = _episode(env, motion, frame)
    sent = []
    for step in range(3):
        actions = torch.full((n, j), float(step + 1))
        actions[0, 0] = 1e3  # beyond the clip
        before = episode.actions
        commanded = kernels.joint_targets(spec, actions, episode, delay, offset)
        episode = commanded.episode
        assert torch.equal(episode.last_actions, before)  # the previous step's actions
        sent.append(episode.actions)
    assert episode.actions[0, 0] == spec.cfg.command.action_clip
    base = kernels.action_base(spec, motion, frame) + offset
    for env_id, d in enumerate(delay.tolist()):  # each env applies the action of d steps ago
        applied = sent[2 - d][env_id]
        torch.testing.assert_close(commanded.targets[env_id],
                                   base[env_id] + spec.action_scale * applied)


def test_restart_resets_only_the_fresh_rows(env):
    spec = env.spec
    n, j = env.num_envs, env.num_actions
    fresh = torch.tensor([True, False, True])
    motion, frame = torch.tensor([1, 1, 1]), torch.tensor([7, 8, 9])
    new_motion, new_frame = torch.tensor([0, 0, 1]), torch.tensor([2, 3, 4])
    episode = _episode(env, motion, frame, fill=1.0)
    half = torch.full((n, 2 + j), 0.5)  # uniform 0.5 ↦ zero noise
    restarted = kernels.restart(spec, fresh, new_motion, new_frame, half, episode,
                                torch.zeros(n, dtype=torch.bool))
    new = restarted.episode
    assert new.motion.tolist() == [0, 1, 1] and new.frame.tolist() == [2, 8, 4]
    for row, kept in enumerate((~fresh).tolist()):
        expected = 1.0 if kept else 0.0
        assert torch.all(new.actions[row] == expected)
        assert torch.all(new.action_queue[:, row] == expected)
        assert torch.all(new.last_actions[row] == 2 * expected)
        assert new.error_sum[row] == expected == new.error_max[row]
    assert torch.all(episode.actions == 1.0)  # the kernel returns a new state
    i = spec.bank.flat_index(new_motion, new_frame)
    torch.testing.assert_close(restarted.qpos[:, :3].float(), spec.bank.root_pos_w[i])
    torch.testing.assert_close(restarted.qpos[:, 7:].float(), spec.bank.joint_pos[i])
    assert restarted.qvel.shape == (n, 6 + j)


def test_a_share_of_starts_begins_at_frame_0_at_rest_and_the_others_keep_their_draws(g1_23):
    clips = [lopsided_clip(g1_23), standing_clip(g1_23, frames=30)]
    plain = TrackingEnv(task_preset("ams"), g1_23, clips, 8, seed=0)
    cfg = task_preset("ams")
    cfg.command = dataclasses.replace(cfg.command, rest_start_share=0.25)
    shared = TrackingEnv(cfg, g1_23, clips, 8, seed=0)
    motion = torch.tensor([0, 1, 0, 1, 0, 1, 0, 0])
    u_bin = torch.tensor([0.0, 0.1, 0.24, 0.25, 0.4, 0.7, 0.9, 0.99])
    u_frame = torch.linspace(0.05, 0.95, 8)
    before, none_at_rest = kernels.start_frame(plain.spec, motion, u_bin, u_frame,
                                               plain.adaptive)
    assert not none_at_rest.any()  # without the share: the bins' own frames, untouched
    assert torch.equal(before, plain.bank.start_frame(
        motion, u_bin, u_frame, plain.adaptive.start_probs, plain.adaptive.start_bin_frames))
    frame, at_rest = kernels.start_frame(shared.spec, motion, u_bin, u_frame, shared.adaptive)
    assert at_rest.tolist() == [True] * 3 + [False] * 5
    assert torch.all(frame[:3] == 0)
    rescaled = (u_bin[3:] - 0.25) / 0.75
    assert torch.equal(frame[3:], shared.bank.start_frame(
        motion[3:], rescaled, u_frame[3:], shared.adaptive.start_probs,
        shared.adaptive.start_bin_frames))
    # The moving clip's rows: still where at rest, moving as the reference where not.
    episode = _episode(shared, motion, frame)
    half = torch.full((8, 2 + shared.num_actions), 0.5)  # uniform 0.5 ↦ zero noise
    restarted = kernels.restart(shared.spec, torch.ones(8, dtype=torch.bool), motion, frame,
                                half, episode, at_rest)
    i = shared.bank.flat_index(motion, frame)
    assert torch.all(restarted.qvel[at_rest] == 0)
    moving = restarted.qvel[6:, 6:].float()
    assert moving.abs().max() > 0.1
    torch.testing.assert_close(moving, shared.bank.joint_vel[i[6:]])
    torch.testing.assert_close(restarted.qpos[:, 7:].float(), shared.bank.joint_pos[i])
    for env in (plain, shared):
        env.close()


def test_evaluate_times_out_at_the_clips_last_frame(env):
    spec = env.spec
    n, j = env.num_envs, env.num_actions
    last = spec.bank.lengths - 2  # the step from here reaches each clip's final frame
    motion = torch.tensor([0, 1, 1])
    frame = torch.stack([last[0], last[1], last[1] - 5])
    env.reset_to(torch.arange(n), motion, frame)
    out = kernels.evaluate(spec, env.backend.raw, _episode(env, motion, frame), env.adaptive,
                           torch.zeros(n, dtype=torch.long), torch.full((n, 4 + j), 0.5))
    assert out.time_out.tolist() == [True, True, False]
    assert not out.terminated.any()
    assert out.dones.tolist() == [True, True, False]
    assert out.restart.episode.episode_step.tolist() == [0, 0, 1]
    assert out.restart.episode.frame.tolist()[2] == int(frame[2]) + 1  # not done: advanced
    assert torch.isfinite(out.rewards).all() and out.finished[:, 0].tolist() == [0, 1, 1]
