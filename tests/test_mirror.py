"""Left-right mirror symmetry: the G1's map, mirrored clips, and the observation mirror
checked against the real environment stepping a clip and its mirror image."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from ams.robot import Robot
from ams.robot.g1 import mirror_joint_sign, mirror_permutation
from ams.task.config import task_preset
from ams.task.env import TrackingEnv
from ams.task.mirror import TaskMirror, augment, mirror_clip

from .conftest import lopsided_clip


def test_the_mirror_map_reflects_forward_kinematics(g1_23: Robot) -> None:
    """Mirrored joint angles put every body at the reflection of its twin's place."""
    model, data = g1_23.model, mujoco.MjData(g1_23.model)
    perm = mirror_permutation(g1_23.joint_names)
    signs = np.array([mirror_joint_sign(j) for j in g1_23.joint_names])
    bodies = mirror_permutation(g1_23.body_names)
    rng = np.random.default_rng(0)
    lo, hi = g1_23.joint_limits.T
    for _ in range(5):
        q = rng.uniform(lo, hi)
        positions = []
        for joints in (q, q[perm] * signs):
            data.qpos[:] = 0
            data.qpos[3] = 1.0
            data.qpos[g1_23.qpos_adr] = joints
            mujoco.mj_kinematics(model, data)
            positions.append(data.xpos[1:].copy())
        reflected = positions[0][bodies] * np.array([1.0, -1.0, 1.0])
        np.testing.assert_allclose(positions[1], reflected, atol=2e-3)


def test_a_mirrored_clip_mirrors_back(g1_23: Robot) -> None:
    clip = lopsided_clip(g1_23)
    twice = mirror_clip(mirror_clip(clip, g1_23), g1_23)
    np.testing.assert_allclose(twice.body_pos_w, clip.body_pos_w, atol=1e-9)
    np.testing.assert_allclose(twice.joint_pos, clip.joint_pos)
    mirrored = mirror_clip(clip, g1_23)
    assert np.allclose(mirrored.root_pos[:, 1], -clip.root_pos[:, 1])
    assert not np.allclose(mirrored.joint_pos, clip.joint_pos)


@pytest.mark.parametrize("student_extras", [((), False), ((2, 5), True)],
                         ids=["student", "student-lookahead-base-state"])
def test_observations_of_the_mirrored_clip_are_the_mirrored_observations(
        g1_23: Robot, student_extras: tuple[tuple[int, ...], bool]) -> None:
    """Two robots, one on a clip and one on its mirror image, started on the same frame and
    driven by mirrored actions: each observation group of the second is the mirror of the
    first's (exactly at the start, within the physics' own asymmetry after steps)."""
    clip = lopsided_clip(g1_23)
    cfg = task_preset("ams")
    cfg.command = dataclasses.replace(cfg.command, init_joint_noise=0.0, init_root_noise=0.0)
    future, base_state = student_extras
    cfg.observations = dataclasses.replace(cfg.observations, student_future_steps=future,
                                           student_base_state=base_state)
    env = TrackingEnv(cfg, g1_23, [clip, mirror_clip(clip, g1_23)], num_envs=2, seed=0)
    assert env.student_obs_size == (410 + len(future) * (23 + 9) + 6 * base_state)
    mirror = TaskMirror(g1_23, env.bodies, len(cfg.command.future_steps),
                        cfg.observations.history, len(future), base_state)
    obs = env.reset_to(torch.arange(2), torch.tensor([0, 1]), torch.tensor([5, 5]))
    for group in ("teacher", "student"):
        assert obs[group].shape[1] == len(mirror.groups[group][0])
        torch.testing.assert_close(obs[group][1], mirror.observation(group, obs[group][0]),
                                   atol=2e-3, rtol=0)
    generator = torch.Generator().manual_seed(1)
    for _ in range(3):
        a = 0.3 * torch.randn(env.num_actions, generator=generator)
        obs, _, dones, _ = env.step(torch.stack([a, mirror.actions(a)]))
        assert not dones.any()
    for group in ("teacher", "student"):
        torch.testing.assert_close(obs[group][1], mirror.observation(group, obs[group][0]),
                                   atol=0.05, rtol=0)
    env.close()


def test_augment_appends_the_mirror_image(g1_23: Robot) -> None:
    from tensordict import TensorDict

    class Env:
        mirror = TaskMirror(g1_23, ["pelvis", "left_knee_link", "right_knee_link"], 1, 1)

    size = len(Env.mirror.groups["teacher"][0])
    obs = TensorDict({"teacher": torch.randn(4, size)}, batch_size=[4])
    actions = torch.randn(4, g1_23.num_dof)
    obs2, actions2 = augment(Env(), obs, actions)
    assert obs2.batch_size[0] == 8 and actions2.shape == (8, g1_23.num_dof)
    torch.testing.assert_close(obs2["teacher"][:4], obs["teacher"])
    again = Env.mirror.observation("teacher", obs2["teacher"][4:])
    torch.testing.assert_close(again, obs["teacher"])
    torch.testing.assert_close(Env.mirror.actions(actions2[4:]), actions)


@pytest.mark.slow
def test_ams_motion_mirror_adds_the_mirrored_twins(g1_23: Robot, tmp_path) -> None:
    from ams.motion.library import Library

    from .conftest import run_ams

    lib = Library(tmp_path / "lib")
    lib.add(lopsided_clip(g1_23))
    lib.save()
    for _ in range(2):  # a second run finds the twin already there
        result = run_ams("motion", "mirror", tmp_path / "lib")
        assert result.returncode == 0, result.stderr
    lib = Library.open(tmp_path / "lib")
    assert sorted(lib.entries) == ["lopsided", "lopsided_mirrored"]
    twin = lib.load("lopsided_mirrored")
    np.testing.assert_allclose(twin.root_pos[:, 1], -lib.load("lopsided").root_pos[:, 1])
    assert run_ams("motion", "check", tmp_path / "lib").returncode == 0


def test_the_lean_mirror_loss_equals_rsl_rls(g1_23: Robot) -> None:
    """MirrorLoss skips the graph of the target half: its loss and the actor's gradient
    must be rsl-rl's own for the same minibatch."""
    from types import SimpleNamespace

    from rsl_rl.extensions import Symmetry
    from tensordict import TensorDict

    from ams.learn.config import PpoConfig
    from ams.learn.models import build_model, model_spec
    from ams.learn.symmetry import MirrorLoss

    class Env:
        mirror = TaskMirror(g1_23, ["pelvis", "left_knee_link", "right_knee_link"], 1, 1)

    size = len(Env.mirror.groups["teacher"][0])
    torch.manual_seed(0)
    obs = TensorDict({"teacher": torch.randn(16, size)}, batch_size=[16])
    actor = build_model(model_spec(PpoConfig(hidden_dims=(32, 32)), stochastic=True), obs,
                        {"actor": ["teacher"]}, "actor", g1_23.num_dof)
    actor.update_normalization(obs)  # a fitted normaliser, as in any update after the first
    results = []
    for kind in (Symmetry, MirrorLoss):
        actor.zero_grad()
        loss = kind(Env(), augment, use_mirror_loss=True, mirror_loss_coeff=1.0).compute_loss(
            actor, SimpleNamespace(observations=obs.clone()), 16)
        loss.backward()
        results.append((loss.detach(), [p.grad.clone() for p in actor.parameters()
                                        if p.grad is not None]))
    (rsl_loss, rsl_grads), (lean_loss, lean_grads) = results
    assert rsl_loss > 0  # an untrained policy is not symmetric
    torch.testing.assert_close(lean_loss, rsl_loss)
    assert len(lean_grads) == len(rsl_grads) > 0
    for lean, rsl in zip(lean_grads, rsl_grads, strict=True):
        torch.testing.assert_close(lean, rsl, rtol=1e-4, atol=1e-6)
