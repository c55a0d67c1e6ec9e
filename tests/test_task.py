"""The tracking task on the real CPU MuJoCo backend: rewards, priors, terminations,
observations, invariance and determinism."""

import copy
import dataclasses

import numpy as np
import pytest
import torch

from ams.errors import AmsError
from ams.motion.clip import clip_from_joints
from ams.task.config import Runtime, task_preset
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference

EXACT = dict(init_joint_noise=0.0, init_root_noise=0.0)
ONE_THREAD = Runtime(threads=1)  # these small environments run fastest on one


def _preset(name="ams", **command):
    cfg = task_preset(name)
    cfg.command = dataclasses.replace(cfg.command, **EXACT, **command)
    return cfg


def _synthetic(clip):
    twin = copy.deepcopy(clip)
    twin.name, twin.source, twin.support_foot = "balance", "synthetic", "left"
    return twin


@pytest.fixture(scope="module")
def stand(g1_23):
    return standing_reference(g1_23, seconds=2.0)


def _perturbed_env(env, joint_delta=0.0, root_delta=(0, 0, 0), yaw=0.0, pitch=0.0,
                   qvel_delta=0.0):
    """Put every env on frame 10 of motion 0, then disturb the robot, not the reference."""
    ids = torch.arange(env.num_envs)
    env.reset_to(ids, torch.zeros_like(ids), torch.full_like(ids, 10))
    backend = env.backend
    qpos = backend.qpos.astype(np.float64).copy()
    qvel = backend.qvel.astype(np.float64).copy()
    qpos[:, :3] += root_delta
    cy, sy, cp, sp = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    qpos[:, 3:7] = [cy * cp, -sy * sp, cy * sp, sy * cp]  # yaw after pitch
    qpos[:, 7:] += joint_delta
    qvel += qvel_delta
    backend.reset(ids.numpy(), qpos, qvel)
    return env.context()


def test_every_tracking_term_peaks_at_the_reference_and_falls_with_error(g1_23, stand):
    env = TrackingEnv(_preset(), g1_23, [_synthetic(stand)], num_envs=1, runtime=ONE_THREAD)
    terminated = torch.zeros(1, dtype=torch.bool)
    env.reward(_perturbed_env(env), terminated)
    exact = {k: float(v) / (env.step_dt * t.weight) for t in env.spec.terms
             for k, v in env.info.terms.items() if k == t.name}
    for name in ("anchor_pos", "anchor_ori", "body_pos", "body_ori", "body_lin_vel",
                 "body_ang_vel", "joint_pos", "com_support", "com_alignment"):
        assert exact[name] == pytest.approx(1.0, abs=1e-4), name
    env.reward(_perturbed_env(env, root_delta=(0.1, 0.1, 0.0)), terminated)
    shifted = float(env.info.terms["com_alignment"]) / env.step_dt  # relative to the feet
    assert shifted == pytest.approx(1.0, abs=1e-4)
    disturbances = {
        "anchor_pos": dict(root_delta=(0.1, 0.0, 0.05)),
        "anchor_ori": dict(yaw=0.4),
        "body_pos": dict(joint_delta=0.3),
        "body_ori": dict(joint_delta=0.3),
        "body_lin_vel": dict(qvel_delta=0.5),
        "body_ang_vel": dict(qvel_delta=0.5),
        "joint_pos": dict(joint_delta=0.3),
        "com_support": dict(pitch=0.3),  # feet swing out from under the CoM
        "com_alignment": dict(pitch=0.05),
    }
    for name, change in disturbances.items():
        values = []
        for scale in (1.0, 2.0):
            scaled = {k: tuple(scale * np.asarray(v)) if isinstance(v, tuple) else scale * v
                      for k, v in change.items()}
            env.reward(_perturbed_env(env, **scaled), terminated)
            values.append(float(env.info.terms[name]))
        top = exact[name] * env.step_dt * next(t.weight for t in env.spec.terms if t.name == name)
        assert top > values[0] > values[1] >= 0.0, (name, top, values)


def test_penalties_are_zero_at_rest_and_grow_with_their_cause(g1_23, stand):
    env = TrackingEnv(_preset(), g1_23, [stand], num_envs=1, runtime=ONE_THREAD)
    ctx = _perturbed_env(env)
    env.reward(ctx, torch.zeros(1, dtype=torch.bool))
    for name in ("action_rate", "joint_limit", "undesired_contacts", "termination"):
        assert float(env.info.terms[name]) == 0.0, name
    ctx.actions = torch.ones(1, 23)
    env.reward(ctx, torch.ones(1, dtype=torch.bool))
    assert float(env.info.terms["action_rate"]) < 0 and float(env.info.terms["termination"]) < 0
    knee = g1_23.joint_names.index("left_knee_joint")
    limits = np.zeros(23)
    limits[knee] = g1_23.joint_limits[knee, 1] - g1_23.default_joint_pos[knee] - 0.01
    env.reward(_perturbed_env(env, joint_delta=limits), torch.zeros(1, dtype=torch.bool))
    assert float(env.info.terms["joint_limit"]) < 0


@pytest.mark.parametrize("preset, mocap_prior, synthetic_prior", [
    ("ams", False, True), ("general-only", None, None), ("all-rewards-all-data", True, True),
    ("hub", True, True), ("omnih2o", None, None),
])
def test_balance_priors_switch_by_clip_source(g1_23, stand, preset, mocap_prior,
                                              synthetic_prior):
    env = TrackingEnv(_preset(preset), g1_23, [stand, _synthetic(stand)], num_envs=2,
                      runtime=ONE_THREAD)
    ids = torch.arange(2)
    env.reset_to(ids, torch.tensor([0, 1]), torch.tensor([5, 5]))
    for _ in range(3):  # settle the feet onto the floor (the keyframe hovers 1.5 mm above)
        env.step(torch.zeros(2, 23))
    if mocap_prior is None:
        assert "com_support" not in env.info.terms
        return
    for term in ("com_support", "contact_consistency"):
        value = env.info.terms[term]
        assert (float(value[0]) > 0) == mocap_prior, (term, value)
        assert (float(value[1]) > 0) == synthetic_prior, (term, value)


def test_a_pushed_over_robot_terminates(g1_23, stand):
    env = TrackingEnv(_preset(), g1_23, [stand], num_envs=2, runtime=ONE_THREAD)
    zeros = torch.zeros(2, dtype=torch.long)
    env.reset_to(torch.arange(2), zeros, zeros)
    env.backend.add_root_velocity(np.array([0]), np.array([[0.0, 4.0, 0.0, 6.0, 0.0, 0.0]]))
    fired = None
    for _ in range(40):
        _, _, dones, info = env.step(torch.zeros(2, 23))
        if dones[0]:
            fired = [name for name, hit in info.terminations.items() if hit[0]]
            break
    assert fired, "the pushed robot never terminated"
    assert not info.time_outs[0]
    assert env.episode_records[-1].failed and env.episode_records[-1].motion == 0


def test_a_finished_episode_restarts_with_a_fresh_history(g1_23, stand):
    """The observation returned with done is the new episode's first one: a clip frame to
    track from, step 0, and a student history of that first proprioception repeated."""
    cfg = _preset()
    env = TrackingEnv(cfg, g1_23, [stand], num_envs=2, runtime=ONE_THREAD)
    zeros = torch.zeros(2, dtype=torch.long)
    env.reset_to(torch.arange(2), zeros, zeros)
    env.backend.add_root_velocity(np.array([0]), np.array([[0.0, 4.0, 0.0, 6.0, 0.0, 0.0]]))
    steps = 0
    while steps < 40:
        obs, _, dones, _ = env.step(torch.zeros(2, 23))
        steps += 1
        if dones[0]:
            break
    assert dones[0] and not dones[1]
    assert env.episode_records[-1].frames == steps
    assert int(env.episode_step[0]) == 0 and int(env.episode_step[1]) == steps
    assert 0 <= int(env.frame[0]) < int(env.bank.lengths[0])
    k, width = cfg.observations.history, 3 * 23 + 6
    history = obs["student"][:, :k * width].reshape(2, k, width)
    assert torch.equal(history[0], history[0, :1].expand(k, -1))  # one proprioception, k times
    assert not torch.equal(history[1], history[1, :1].expand(k, -1))


def test_termination_scale_widens_the_tracking_rules_but_not_the_fall(g1_23, stand):
    from ams.task.terminations import terminations

    env = TrackingEnv(_preset(), g1_23, [stand], num_envs=1, runtime=ONE_THREAD)
    ctx = env.context()
    lifted = ctx.body_pos + torch.tensor([0.0, 0.0, 0.3])  # every tracked body 0.3 m high
    ctx = dataclasses.replace(ctx, body_pos=lifted,
                              body_deviation=(lifted - ctx.ref.body_pos_w).norm(dim=-1).mean(-1))
    rules = env.cfg.terminations
    limits = env.spec.joint_limits
    strict = terminations(ctx, rules, env.spec.end_effectors, limits)
    lenient = terminations(ctx, rules, env.spec.end_effectors, limits, scale=torch.tensor(2.0))
    assert strict["anchor_height"] and strict["end_effector_height"]
    assert not lenient["anchor_height"] and not lenient["end_effector_height"]
    low = dataclasses.replace(ctx, state=dataclasses.replace(
        ctx.state, body_pos_w=ctx.state.body_pos_w * torch.tensor([1.0, 1.0, 0.1])))
    assert terminations(low, rules, env.spec.end_effectors, limits,
                        scale=torch.tensor(2.0))["fall"]


def test_a_synthetic_only_foot_height_rule_leaves_the_mocap_clips_at_the_default(
        g1_23, stand):
    """``end_effector_height_synthetic``: 0.2 m off ends a balance clip's episode at 0.12
    and leaves a MoCap clip's at BeyondMimic's 0.25."""
    from ams.task.terminations import terminations

    cfg = _preset()
    cfg.terminations = dataclasses.replace(cfg.terminations,
                                           end_effector_height_synthetic=0.12)
    env = TrackingEnv(cfg, g1_23, [stand, _synthetic(stand)], num_envs=2, runtime=ONE_THREAD)
    ids = torch.arange(2)
    env.reset_to(ids, ids, torch.zeros_like(ids))  # env 0 on the MoCap clip, 1 synthetic
    ctx = env.context()
    assert ctx.is_synthetic.tolist() == [False, True]
    raised = ctx.body_pos + torch.tensor([0.0, 0.0, 0.2])
    ctx = dataclasses.replace(ctx, body_pos=raised)
    rules = terminations(ctx, cfg.terminations, env.spec.end_effectors, env.spec.joint_limits)
    assert rules["end_effector_height"].tolist() == [False, True]
    lenient = terminations(ctx, cfg.terminations, env.spec.end_effectors,
                           env.spec.joint_limits, scale=torch.tensor(2.0))
    assert lenient["end_effector_height"].tolist() == [False, False]


@pytest.mark.parametrize("margin", [None, 0.05])
def test_a_joint_driven_past_its_stop_ends_the_episode_where_the_guard_would(
        g1_23, stand, margin):
    """MuJoCo's stops give under load; with ``joint_overrun`` set, an episode ends where
    the deployment guard would stop the policy (0.05 rad past), before any tracking rule.
    Measured: off, the pushed ankle runs 23 steps to a foot-height failure; on, 6 steps."""
    cfg = _preset()
    cfg.terminations = dataclasses.replace(cfg.terminations, joint_overrun=margin)
    env = TrackingEnv(cfg, g1_23, [stand], num_envs=2, runtime=ONE_THREAD)
    zeros = torch.zeros(2, dtype=torch.long)
    env.reset_to(torch.arange(2), zeros, zeros)
    push = torch.zeros(2, 23)
    push[0, g1_23.joint_names.index("left_ankle_pitch_joint")] = 10.0  # target far past
    steps = 0
    while steps < 40:
        joints = env.backend.state.joint_pos
        _, _, dones, info = env.step(push)
        steps += 1
        if dones.any():
            break
    assert dones.tolist() == [True, False]
    assert ("joint_overrun" in env.episode_records[-1].ended_by) == (margin is not None)
    fired = {name for name, hit in info.terminations.items() if hit[0]}
    low, high = g1_23.joint_limits[:, 0], g1_23.joint_limits[:, 1]
    if margin is None:
        assert "joint_overrun" not in fired and steps > 12
    else:
        assert fired == {"joint_overrun"} and steps <= 12
        before = joints[0].numpy()  # the state of the step before: still inside the margin
        assert max((low - before).max(), (before - high).max()) <= margin


@pytest.mark.parametrize("clearance", [None, 0.03])
def test_a_foot_left_on_the_floor_under_a_lifted_reference_ends_the_episode(
        g1_23, stand, clearance):
    """The toe rest: the reference lifts the left foot 10 cm while the robot keeps it on
    the floor. With ``swing_foot_contact`` set the episode ends on that contact at once;
    without it it runs on (10 cm is inside the foot-height rule)."""
    from ams.task.terminations import RULES

    lifted = copy.deepcopy(stand)
    foot = g1_23.body_names.index(g1_23.foot_bodies[0])
    lifted.body_pos_w[:, foot, 2] += 0.1
    lifted.contacts[:, 0] = False
    cfg = _preset()
    cfg.terminations = dataclasses.replace(cfg.terminations, swing_foot_contact=clearance)
    env = TrackingEnv(cfg, g1_23, [lifted], num_envs=1, runtime=ONE_THREAD)
    left, right = env.bank.foot_clearance[0].tolist()
    assert 0.09 < left < 0.11 and abs(right) < 0.01
    zeros = torch.zeros(1, dtype=torch.long)
    env.reset_to(torch.arange(1), zeros, zeros)
    fired = set()
    for _ in range(10):  # the first step after a reset has no contact forces yet
        _, _, dones, info = env.step(torch.zeros(1, 23))
        if dones[0]:
            fired = {name for name, hit in info.terminations.items() if hit[0]}
            break
    assert fired == ({"swing_foot_contact"} if clearance is not None else set())
    assert tuple(info.terminations) == RULES  # the order an episode's record packs them in
    if clearance is not None:  # the record names the rule (training logs each rule's share)
        assert env.episode_records[-1].ended_by == ("swing_foot_contact",)


def test_a_negative_swing_foot_clearance_is_refused() -> None:
    from ams.task.config import TerminationConfig

    with pytest.raises(AmsError, match="swing_foot_contact"):
        TerminationConfig(swing_foot_contact=-0.01)


def test_stiff_joint_limits_hold_a_pushed_joint_at_its_stop_in_training(g1_23, stand):
    """``stiff_joint_limits``: the training scene's stops as stiff as MuJoCo keeps stable,
    nearer a robot's. Measured: the pushed ankle settles 0.11-0.12 rad past its stop on the
    MJCF's soft limits, 0.005 on the stiff ones; the shared robot keeps its soft model."""
    soft_solref = g1_23.model.jnt_solref.copy()
    ankle = g1_23.joint_names.index("left_ankle_pitch_joint")
    past = {}
    for stiff in (False, True):
        cfg = _preset()
        cfg.stiff_joint_limits = stiff
        env = TrackingEnv(cfg, g1_23, [stand], num_envs=1, runtime=ONE_THREAD)
        env.reset_to(torch.arange(1), torch.zeros(1, dtype=torch.long),
                     torch.zeros(1, dtype=torch.long))
        push = torch.zeros(1, 23)
        push[0, ankle] = 10.0  # a target far past the upper stop
        for _ in range(9):
            env.step(push)
        past[stiff] = env.backend.state.joint_pos[0, ankle].item() - g1_23.joint_limits[ankle, 1]
    assert past[False] > 0.08 and past[True] < 0.02
    assert np.array_equal(g1_23.model.jnt_solref, soft_solref)


@pytest.mark.parametrize("history, future", [(5, (1, 2, 4, 8)), (2, (1,))])
def test_observation_sizes_match_the_config(g1_23, stand, history, future):
    cfg = _preset(future_steps=future)
    cfg.observations.history = history
    env = TrackingEnv(cfg, g1_23, [stand], num_envs=3, runtime=ONE_THREAD)
    obs, reward, dones, _ = env.step(torch.zeros(3, 23))
    assert obs["teacher"].shape == (3, env.teacher_obs_size)
    assert obs["student"].shape == (3, env.student_obs_size)
    assert reward.shape == (3,) and dones.shape == (3,)
    assert torch.isfinite(obs["teacher"]).all() and torch.isfinite(obs["student"]).all()


def _shifted(clip, robot, offset):
    return clip_from_joints(robot, name="far", fps=clip.fps, root_pos=clip.root_pos + offset,
                            root_quat=clip.root_quat, joint_pos=clip.joint_pos)


def test_student_observation_is_invariant_to_shifting_the_world(g1_23, real_clip_29, tmp_path):
    from ams.motion.importers import import_file

    real_clip_29.save(tmp_path / "real.npz")
    [real] = import_file(tmp_path / "real.npz", g1_23)
    far = _shifted(real, g1_23, np.array([7.0, -4.0, 0.0]))
    env = TrackingEnv(_preset(), g1_23, [real, far], num_envs=2, runtime=ONE_THREAD)
    obs = env.reset_to(torch.arange(2), torch.tensor([0, 1]), torch.tensor([40, 40]))
    noise = torch.randn(10, 23, generator=torch.Generator().manual_seed(0)) * 0.05
    for step in range(10):
        torch.testing.assert_close(obs["student"][0], obs["student"][1], atol=2e-3, rtol=0)
        # Open loop: PD targets on the reference joints, plus the same noise for both.
        follow = (env.context().ref.joint_pos - env.spec.default_joint_pos) / env.spec.action_scale
        obs, _, dones, _ = env.step(follow + noise[step])
        assert not dones.any()
    assert (env.backend.state.body_pos_w[1, 0, :2] - env.backend.state.body_pos_w[0, 0, :2]
            ).sub(torch.tensor([7.0, -4.0])).abs().max() < 1e-3


def test_same_seed_same_rollout(g1_23, stand):
    def rollout():
        cfg = task_preset("ams")
        cfg.randomization.enabled = True
        env = TrackingEnv(cfg, g1_23, [stand, _synthetic(stand)], num_envs=4, seed=7,
                          runtime=Runtime(threads=2))
        actions = torch.randn(30, 4, 23, generator=torch.Generator().manual_seed(1))
        trace = []
        for a in actions:
            obs, reward, dones, _ = env.step(a)
            trace.append(torch.cat([obs["teacher"].flatten(), reward, dones.float()]))
        env.close()
        return torch.stack(trace)

    first, second = rollout(), rollout()
    assert torch.equal(first, second)


def test_residual_actions_command_the_reference_joints(g1_23, real_clip_29, tmp_path):
    from ams.motion.importers import import_file

    real_clip_29.save(tmp_path / "real.npz")
    [real] = import_file(tmp_path / "real.npz", g1_23)
    env = TrackingEnv(_preset(action_offset="reference"), g1_23, [real], num_envs=2,
                      runtime=ONE_THREAD)
    env.reset_to(torch.arange(2), torch.zeros(2, dtype=torch.long), torch.tensor([10, 50]))
    env.step(torch.zeros(2, 23))
    commanded = torch.from_numpy(env.backend.ctrl).float()
    torch.testing.assert_close(commanded, env.bank.joint_pos[torch.tensor([11, 51])])
    with pytest.raises(Exception, match="action_offset must be one of default, reference"):
        TrackingEnv(_preset(action_offset="sideways"), g1_23, [real], num_envs=1,
                    runtime=ONE_THREAD)


@pytest.mark.slow
def test_compiled_task_maths_match_eager(g1_23, stand):
    """`compile=True` (the laptop budget's setting) must change speed, never results:
    the same seed gives the same terminations and, to float rounding, the same numbers."""
    actions = 0.3 * torch.randn(12, 3, 23, generator=torch.Generator().manual_seed(2))
    traces = []
    for compile_task in (False, True):
        env = TrackingEnv(task_preset("ams"), g1_23, [stand, _synthetic(stand)], num_envs=3,
                          seed=5, runtime=Runtime(compile=compile_task))
        trace = []
        for a in actions:
            obs, reward, dones, _ = env.step(a)
            trace.append((obs["teacher"], obs["student"], reward, dones))
        env.close()
        traces.append(trace)
    from torch._dynamo.utils import counters

    assert counters["stats"]["unique_graphs"] > 0  # inductor really ran, no eager fallback
    for eager, fused in zip(*traces, strict=True):
        assert torch.equal(eager[3], fused[3])
        for x, y in zip(eager[:3], fused[:3], strict=True):
            torch.testing.assert_close(x, y, atol=1e-4, rtol=1e-4)


def test_feedforward_targets_stop_the_stance_legs_sagging(g1_23, stand):
    """Replaying the reference joints alone, the soft PD lets the legs sag by torque/kp;
    with the inverse-dynamics feedforward the same zero action holds the pose."""
    sag = {}
    for mode in ("reference", "feedforward"):
        env = TrackingEnv(_preset(action_offset=mode), g1_23, [stand], num_envs=1,
                          runtime=ONE_THREAD)
        env.keep_context = True
        env.reset_to(torch.arange(1), torch.zeros(1, dtype=torch.long),
                     torch.zeros(1, dtype=torch.long))
        for _ in range(15):
            _, _, dones, info = env.step(torch.zeros(1, 23))
            assert not dones.any()
        ctx = info.context
        sag[mode] = float((ctx.state.joint_pos - ctx.ref.joint_pos).abs().max())
    assert sag["reference"] > 0.05  # rad: the knees and hips give under the robot's weight
    assert sag["feedforward"] < 0.3 * sag["reference"]


def _pelvis_heights(robot, assist, scale: float, steps: int = 120) -> np.ndarray:
    from ams.task.config import AssistConfig, TerminationConfig

    cfg = task_preset("ams")
    cfg.assist = AssistConfig() if assist else None
    cfg.terminations = TerminationConfig.off()
    cfg.command = dataclasses.replace(cfg.command, init_joint_noise=0.0, init_root_noise=0.0)
    env = TrackingEnv(cfg, robot, [standing_reference(robot, 4.0)], num_envs=2, seed=0)
    env.adaptive.assist_scale.fill_(scale)
    env.reset_to(torch.arange(2), torch.zeros(2, dtype=torch.long), torch.zeros(2,
                                                                              dtype=torch.long))
    heights = []
    for _ in range(steps):
        env.step(torch.zeros(2, env.num_actions))
        heights.append(env.backend.state.body_pos_w[0, 0, 2].item())
    env.close()
    return np.array(heights)


def test_the_pelvis_assist_holds_the_robot_up_and_fades_to_nothing(g1_23):
    """Under the soft gains a zero-action robot sinks and falls within ~1.5 s; the assist
    keeps it at the reference; at scale 0 the physics is exactly that without assist."""
    free = _pelvis_heights(g1_23, assist=False, scale=1.0)
    held = _pelvis_heights(g1_23, assist=True, scale=1.0)
    faded = _pelvis_heights(g1_23, assist=True, scale=0.0)
    assert free.min() < 0.4 and held.min() > 0.6  # sags (the legs are soft), never falls
    np.testing.assert_array_equal(faded, free)


def test_each_step_hands_out_its_own_info(g1_23, stand):
    """An info kept from one step still describes that step after the next one."""
    env = TrackingEnv(_preset(), g1_23, [stand], num_envs=2, runtime=ONE_THREAD)
    _, _, _, first = env.step(torch.zeros(2, 23))
    kept = {k: v.clone() for k, v in first.terms.items()}
    _, _, _, second = env.step(torch.full((2, 23), 0.5))
    assert second is not first
    for name, value in kept.items():
        assert torch.equal(first.terms[name], value)
    env.close()


def test_a_student_saved_before_the_look_ahead_reads_as_without_it() -> None:
    """A student's config.json without ``student_future_steps`` was distilled with none (its
    network's input size); a teacher's without it gives its students today's default."""
    from ams.learn.config import TrainConfig, config_from_run, to_dict
    from ams.task.config import LOOK_AHEAD_STEPS

    section = to_dict(TrainConfig())
    del section["task"]["observations"]["student_future_steps"]
    student = config_from_run({"kind": "student", "train": section, "teacher_train": section},
                              "old")
    assert student.task.observations.student_future_steps == ()
    teacher = config_from_run({"kind": "teacher", "train": section}, "old")
    assert teacher.task.observations.student_future_steps == LOOK_AHEAD_STEPS


def test_a_run_saved_before_the_adaptive_sampling_departures_resumes_without_them() -> None:
    """A config.json from before ``rank_within_source`` / ``refail_share`` ran the paper's
    rule: it reads back as that, where a new run takes today's defaults."""
    from ams.learn.adaptive_sampling import AdaptiveSamplingConfig
    from ams.learn.config import TrainConfig, config_from_run, to_dict

    section = to_dict(TrainConfig())
    for key in ("rank_within_source", "refail_share"):
        del section["adaptive_sampling"][key]
    old = config_from_run({"kind": "teacher", "train": section}, "old").adaptive_sampling
    assert old is not None and (old.rank_within_source, old.refail_share) == (False, None)
    today = AdaptiveSamplingConfig()
    assert (today.rank_within_source, today.refail_share) == (True, 1.0)
    kept = to_dict(TrainConfig())  # a config that names them keeps what it says
    kept["adaptive_sampling"]["refail_share"] = None
    assert config_from_run({"kind": "teacher", "train": kept}, "new") \
        .adaptive_sampling.refail_share is None


def test_a_run_saved_before_the_synthetic_height_rule_resumes_without_it() -> None:
    """A config.json from before ``end_effector_height_synthetic`` ran BeyondMimic's 0.25 m
    on every clip: it reads back as that, where a new run takes today's 0.12 m."""
    from ams.learn.config import TrainConfig, config_from_run, to_dict

    section = to_dict(TrainConfig())
    del section["task"]["terminations"]["end_effector_height_synthetic"]
    old = config_from_run({"kind": "teacher", "train": section}, "old").task.terminations
    assert old.end_effector_height_synthetic is None
    assert TrainConfig().task.terminations.end_effector_height_synthetic == 0.12
    kept = to_dict(TrainConfig())  # a config that names it keeps what it says
    kept["task"]["terminations"]["end_effector_height_synthetic"] = 0.2
    assert config_from_run({"kind": "teacher", "train": kept}, "new") \
        .task.terminations.end_effector_height_synthetic == 0.2


def test_command_latency_is_drawn_per_episode_within_its_range(g1_23, stand):
    env = TrackingEnv(_preset(latency_substeps=(1, 2)), g1_23, [stand], num_envs=16,
                      runtime=ONE_THREAD)
    assert set(env.backend.latency.tolist()) == {1, 2}
    env.close()
    with pytest.raises(AmsError, match="a whole period"):
        TrackingEnv(_preset(latency_substeps=(0, 4)), g1_23, [stand], num_envs=1,
                    runtime=ONE_THREAD)
