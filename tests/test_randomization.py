"""Domain randomisation on the real backend: what is sampled reaches MuJoCo's models, the
actuators and the teacher; the action delay and the pushes act on the robot."""

import dataclasses

import numpy as np
import pytest
import torch

from ams.task.config import RandomizationConfig, Runtime, task_preset
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference
from ams.task.randomization import NUM_OBSERVED

# Every range collapsed to "no change": a test then switches on the one effect it checks.
NEUTRAL = RandomizationConfig(
    enabled=True, friction=(1.0, 1.0), mass_scale=(1.0, 1.0), com_offset=0.0,
    kp_scale=(1.0, 1.0), kd_scale=(1.0, 1.0), joint_offset=0.0,
    push_interval_s=(1e9, 1e9), push_velocity=(0.0, 0.0, 0.0), push_angular=0.0,
    action_delay_steps=(0, 0))


@pytest.fixture(scope="module")
def stand(g1_23):
    return standing_reference(g1_23, seconds=2.0)


def _env(robot, clip, randomization, num_envs=2, action_offset="default", seed=0):
    cfg = task_preset("ams")
    cfg.randomization = randomization
    cfg.command = dataclasses.replace(cfg.command, action_offset=action_offset,
                                      init_joint_noise=0.0, init_root_noise=0.0)
    return TrackingEnv(cfg, robot, [clip], num_envs=num_envs, seed=seed,
                       runtime=Runtime(threads=1))


def test_episode_parameters_reach_the_models_the_actuators_and_the_teacher(g1_23, stand):
    env = _env(g1_23, stand, RandomizationConfig(enabled=True), num_envs=3, seed=4)
    base, p = g1_23.model, env.randomizer.params
    torso = g1_23.body_index("torso_link")  # among bodies without the world: model body +1
    assert len(set(p.friction_scale.round(6))) == 3  # each episode draws its own
    for e, model in enumerate(env.backend.models):
        np.testing.assert_allclose(model.geom_friction[:, 0],
                                   base.geom_friction[:, 0] * p.friction_scale[e])
        np.testing.assert_allclose(model.body_mass[1:], base.body_mass[1:] * p.mass_scale[e])
        np.testing.assert_allclose(model.body_ipos[torso + 1],
                                   base.body_ipos[torso + 1] + p.com_offset[e, torso])
        assert np.abs(p.com_offset[e, torso]).max() > 0
        np.testing.assert_allclose(model.actuator_gainprm[:, 0],
                                   base.actuator_gainprm[:, 0] * p.kp_scale[e])
        np.testing.assert_allclose(model.actuator_biasprm[:, 1],
                                   base.actuator_biasprm[:, 1] * p.kp_scale[e])
        np.testing.assert_allclose(model.actuator_biasprm[:, 2],
                                   base.actuator_biasprm[:, 2] * p.kd_scale[e])
    obs, *_ = env.step(torch.zeros(3, g1_23.num_dof))
    observed = obs["teacher"][:, -(NUM_OBSERVED + g1_23.num_dof):]
    torch.testing.assert_close(observed[:, 0], torch.from_numpy(p.friction_scale).float())
    torch.testing.assert_close(observed[:, NUM_OBSERVED:], env.randomizer.joint_offset)


def test_a_heavier_link_weighs_more_on_the_feet(g1_23, stand):
    light = _env(g1_23, stand, dataclasses.replace(NEUTRAL, mass_scale=(0.8, 0.8)))
    heavy = _env(g1_23, stand, dataclasses.replace(NEUTRAL, mass_scale=(1.2, 1.2)))
    ids = torch.arange(2)
    forces = []
    for env in (light, heavy):
        env.reset_to(ids, torch.zeros_like(ids), torch.zeros_like(ids))
        for _ in range(25):  # settle for half a second
            env.step(torch.zeros(2, g1_23.num_dof))
        forces.append(env.backend.state.contact_force[:, list(env.spec.feet)].sum(-1))
    ratio = forces[1] / forces[0]
    torch.testing.assert_close(ratio, torch.full((2,), 1.5), atol=0.1, rtol=0)


def test_action_delay_applies_the_previous_action(g1_23, stand):
    env = _env(g1_23, stand, dataclasses.replace(NEUTRAL, action_delay_steps=(0, 1)))
    ids = torch.arange(2)
    env.reset_to(ids, torch.zeros_like(ids), torch.zeros_like(ids))
    env.randomizer.delay = torch.tensor([0, 1])  # env 1 acts one policy step late
    first, second = torch.full((2, 23), 0.4), torch.full((2, 23), -0.3)
    env.step(first)
    after_first = env.backend.ctrl.copy()
    env.step(second)
    after_second = env.backend.ctrl.copy()
    default = g1_23.default_joint_pos
    np.testing.assert_allclose(after_first[1], default, atol=1e-6)  # nothing applied yet
    np.testing.assert_allclose(after_second[1], after_first[0], atol=1e-6)
    assert np.abs(after_second[0] - after_first[0]).max() > 0.01


def test_a_due_push_changes_the_root_velocity(g1_23, stand):
    pushed_cfg = dataclasses.replace(NEUTRAL, push_interval_s=(0.0, 0.0),
                                     push_velocity=(1.0, 0.0, 0.0))
    quiet, pushed = _env(g1_23, stand, NEUTRAL), _env(g1_23, stand, pushed_cfg)
    ids = torch.arange(2)
    velocity = []
    for env in (quiet, pushed):
        env.reset_to(ids, torch.zeros_like(ids), torch.zeros_like(ids))
        env.step(torch.zeros(2, g1_23.num_dof))
        velocity.append(env.backend.qvel[:, :3].copy())
    change = velocity[1] - velocity[0]
    assert np.all(np.abs(change[:, 0]) > 0.05)  # x pushes drawn in [-1, 1] m/s
    assert np.all(np.abs(change[:, 0]) > 3 * np.abs(change[:, 1]))
