"""The tracking environment: N robots each following a clip of the library.

One step: actions → PD targets (default pose + scale·a, with per-env delay and calibration
offsets) → physics → rewards and terminations against the reference at the new frame →
reset of finished environments (reference state initialisation) → observations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ams.errors import AmsError
from ams.motion.clip import Clip
from ams.robot import Robot
from ams.sim import MujocoCpuBackend
from ams.sim.backend import SimBackend
from ams.task import observations as obs
from ams.task.config import TaskConfig
from ams.task.context import StepContext, relative_reference
from ams.task.motions import MotionBank
from ams.task.randomization import NUM_OBSERVED, Randomizer
from ams.task.rewards import PENALTIES, TERM_GROUPS, TRACKING
from ams.task.rotations import quat_to_matrix, rotate, rotate_inverse
from ams.task.terminations import terminations
from ams.torch_compile import compiled

SOFT_LIMIT_FACTOR = 0.9
ACTION_OFFSETS = ("default", "reference", "feedforward")
ACTION_CLIP = 10.0


def tracked_bodies(robot: Robot) -> list[str]:
    """BeyondMimic's 14 tracked bodies; the hand is the last wrist link of the variant."""
    def hand(side: str) -> str:
        return [b for b in robot.body_names if b.startswith(f"{side}_wrist")][-1]

    names = ["pelvis"]
    for side in ("left", "right"):
        names += [f"{side}_hip_roll_link", f"{side}_knee_link", f"{side}_ankle_roll_link"]
    names.append("torso_link")
    for side in ("left", "right"):
        names += [f"{side}_shoulder_roll_link", f"{side}_elbow_link", hand(side)]
    return names


@dataclass
class EpisodeRecord:
    """One finished episode, for adaptive sampling and logging."""

    motion: int
    failed: bool
    mean_error: float  # mean body position error over the episode, m
    max_error: float
    frames: int


@dataclass
class StepInfo:
    terms: dict[str, torch.Tensor] = field(default_factory=dict)  # weighted, per env
    errors: dict[str, torch.Tensor] = field(default_factory=dict)  # (N, G) tracking errors
    terminations: dict[str, torch.Tensor] = field(default_factory=dict)
    time_outs: torch.Tensor | None = None
    context: StepContext | None = None  # the step's state before any reset (for evaluation)


class TrackingEnv:
    """Batched motion tracking on the G1, torch in and out."""

    def __init__(self, cfg: TaskConfig, robot: Robot, clips: list[Clip], num_envs: int,
                 seed: int = 0, backend: SimBackend | None = None):
        self.cfg, self.robot, self.num_envs = cfg, robot, num_envs
        self.generator = torch.Generator().manual_seed(seed)
        self.backend = backend or MujocoCpuBackend(
            robot, num_envs, threads=cfg.threads, decimation=cfg.decimation,
            per_env_models=cfg.randomization.enabled)
        self.step_dt = self.backend.step_dt
        self.bodies = tracked_bodies(robot)
        self.body_index = torch.tensor([robot.body_index(b) for b in self.bodies])
        self.anchor = self.bodies.index(cfg.command.anchor_body)
        self.feet = [robot.body_index(b) for b in robot.foot_bodies]
        self.foot_sites_local = self._foot_site_offsets()
        self.end_effectors = [self.bodies.index(b) for b in self.bodies
                              if "ankle" in b or "wrist" in b]
        if cfg.command.action_offset not in ACTION_OFFSETS:
            raise AmsError(f"action_offset must be one of {', '.join(ACTION_OFFSETS)}, got "
                           f"{cfg.command.action_offset!r}")
        self.bank = MotionBank(clips, robot, self.bodies, fps=1.0 / self.step_dt,
                               feedforward=cfg.command.action_offset == "feedforward")
        self.num_motions = self.bank.num_motions
        self.num_actions = robot.num_dof
        self.default_joint_pos = torch.tensor(robot.default_joint_pos, dtype=torch.float32)
        self.action_scale = torch.tensor(0.25 * robot.effort_limit / robot.kp,
                                         dtype=torch.float32)
        self.joint_limits = torch.tensor(robot.joint_limits, dtype=torch.float32)
        mid = robot.joint_limits.mean(1)
        half = 0.5 * (robot.joint_limits[:, 1] - robot.joint_limits[:, 0]) * SOFT_LIMIT_FACTOR
        self.soft_limits = torch.tensor(np.stack([mid - half, mid + half], 1),
                                        dtype=torch.float32)
        self.weight_n = float(robot.mass_kg * 9.81)
        masks = self._body_groups()
        # Group means for the error functions; each tracking term's group shares f_g.
        self.groups = {k: m / m.sum(dim=1, keepdim=True) for k, m in masks.items()}
        self.terms = [t for t in cfg.rewards if not (t.prior and cfg.balance_scope == "none")]
        tracking = [t for t in self.terms if t.sigma is not None]
        self.shares = {}
        for t in tracking:
            mask = masks[TERM_GROUPS.get(t.name, "one")]
            self.shares[t.name] = mask.sum(1) / mask.sum()
        self.sigma = {t.name: torch.full((self.num_motions, len(self.shares[t.name])),
                                         float(t.sigma)) for t in tracking}
        self.sampling_probs = torch.full((self.num_motions,), 1.0 / self.num_motions)
        self.randomizer = Randomizer(cfg.randomization, num_envs, len(robot.body_names),
                                     robot.num_dof, robot.body_index("torso_link"), seed)
        n, j = num_envs, robot.num_dof
        self.motion = torch.zeros(n, dtype=torch.long)
        self.frame = torch.zeros(n, dtype=torch.long)
        self.episode_step = torch.zeros(n, dtype=torch.long)
        self.actions = torch.zeros(n, j)
        self.last_actions = torch.zeros(n, j)
        max_delay = cfg.randomization.action_delay_steps[1] if cfg.randomization.enabled else 0
        self.action_queue = torch.zeros(max_delay + 1, n, j)
        self.history = torch.zeros(n, cfg.observations.history, 3 * j + 6)
        self._history_primed = torch.zeros(n, dtype=torch.bool)
        self.error_sum = torch.zeros(n)
        self.error_max = torch.zeros(n)
        self.episode_records: list[EpisodeRecord] = []
        self.max_episode_steps = int(round(cfg.command.max_episode_s / self.step_dt))
        self.info = StepInfo()
        # Widens the tracking terminations (a training curriculum sets it; evaluation and
        # the paper's rules use 1). A tensor, so that changing it never recompiles.
        self.termination_scale = torch.ones(())
        if cfg.compile:
            for name in ("_joint_targets", "_evaluate", "_observations", "_observe"):
                setattr(self, name, compiled(getattr(self, name)))
        self.reset()

    # -- set-up helpers ------------------------------------------------------------------
    def _foot_site_offsets(self) -> torch.Tensor:
        model = self.robot.model
        return torch.tensor(np.stack([model.site(s).pos for s in self.robot.foot_sites]),
                            dtype=torch.float32)

    def _body_groups(self) -> dict[str, torch.Tensor]:
        lower = torch.tensor([b == "pelvis" or any(k in b for k in ("hip", "knee", "ankle"))
                              for b in self.bodies], dtype=torch.float32)
        return {"body": torch.stack([lower, 1 - lower]), "lower": lower[None],
                "upper": (1 - lower)[None], "one": torch.ones(1, len(self.bodies))}

    @property
    def teacher_obs_size(self) -> int:
        return obs.teacher_size(self.num_actions, len(self.bodies),
                                len(self.cfg.command.future_steps),
                                NUM_OBSERVED + self.num_actions)

    @property
    def student_obs_size(self) -> int:
        return obs.student_size(self.num_actions, self.cfg.observations.history)

    # -- episode control -----------------------------------------------------------------
    def reset(self) -> dict[str, torch.Tensor]:
        self._reset_envs(torch.arange(self.num_envs))
        return self._observe()

    def _reset_envs(self, ids: torch.Tensor) -> None:
        """Reference state initialisation: a motion by sampling probability, a start frame
        uniformly over the clip."""
        n = len(ids)
        if n == 0:
            return
        motion = torch.multinomial(self.sampling_probs, n, replacement=True,
                                   generator=self.generator)
        length = self.bank.lengths[motion]
        frame = (torch.rand(n, generator=self.generator) * (length - 1).float()).long()
        self._start(ids, motion, frame)

    def reset_to(self, ids: torch.Tensor, motion: torch.Tensor, frame: torch.Tensor
                 ) -> dict[str, torch.Tensor]:
        """Start the given environments on (motion, frame), e.g. frame 0 for evaluation;
        returns the observations of all environments."""
        self._start(ids, motion, frame)
        return self._observe()

    def _start(self, ids: torch.Tensor, motion: torch.Tensor, frame: torch.Tensor) -> None:
        n = len(ids)
        cmd = self.cfg.command
        self.motion[ids], self.frame[ids], self.episode_step[ids] = motion, frame, 0
        i = self.bank.flat_index(motion, frame)
        root_pos = self.bank.root_pos_w[i].clone()
        root_pos[:, :2] += cmd.init_root_noise * (2 * torch.rand(n, 2, generator=self.generator)
                                                  - 1)
        root_quat = self.bank.root_quat_w[i]
        joints = self.bank.joint_pos[i] + cmd.init_joint_noise * (
            2 * torch.rand(n, self.num_actions, generator=self.generator) - 1)
        joints = torch.minimum(torch.maximum(joints, self.joint_limits[:, 0]),
                               self.joint_limits[:, 1])
        qpos = torch.cat([root_pos, root_quat, joints], dim=1).double().numpy()
        ang_local = rotate_inverse(quat_to_matrix(root_quat), self.bank.root_ang_vel_w[i])
        qvel = torch.cat([self.bank.root_lin_vel_w[i], ang_local, self.bank.joint_vel[i]],
                         dim=1).double().numpy()
        env_ids = ids.numpy()
        if self.randomizer.enabled:
            self.backend.set_model_params(env_ids, self.randomizer.sample(env_ids))
        self.backend.reset(env_ids, qpos, qvel)
        self.actions[ids] = 0.0
        self.last_actions[ids] = 0.0
        self.action_queue[:, ids] = 0.0
        self.error_sum[ids] = 0.0
        self.error_max[ids] = 0.0
        self.history[ids] = 0.0
        self._history_primed[ids] = False

    def context(self) -> StepContext:
        state = self.backend.state
        ref = self.bank.frame(self.motion, self.frame)
        b = self.body_index
        body_pos, body_rot = state.body_pos_w[:, b], state.body_rot_w[:, b]
        ref_pos, ref_rot = relative_reference(ref, self.anchor, body_pos[:, self.anchor],
                                              body_rot[:, self.anchor])
        foot_rot = state.body_rot_w[:, self.feet]
        foot_pos = state.body_pos_w[:, self.feet] + rotate(foot_rot, self.foot_sites_local)
        return StepContext(
            state=state, ref=ref, body_pos=body_pos, body_rot=body_rot,
            body_lin_vel=state.body_lin_vel_w[:, b], body_ang_vel=state.body_ang_vel_w[:, b],
            ref_body_pos_rel=ref_pos, ref_body_rot_rel=ref_rot, anchor=self.anchor,
            feet=self.feet, foot_pos=foot_pos, foot_vel=state.body_lin_vel_w[:, self.feet],
            foot_rot=foot_rot,
            foot_contact=state.contact_force[:, self.feet] > self.cfg.observations.
            contact_threshold_n,
            actions=self.actions, last_actions=self.last_actions,
            is_synthetic=self.bank.is_synthetic[self.motion],
            body_deviation=(body_pos - ref.body_pos_w).norm(dim=-1).mean(-1),
        )

    def action_base(self) -> torch.Tensor:
        """What a zero action commands: the default pose, or the reference's joints at the
        frame this step moves to (plus, for "feedforward", the offset that supplies that
        frame's inverse-dynamics torques)."""
        mode = self.cfg.command.action_offset
        if mode == "default":
            return self.default_joint_pos.expand(self.num_envs, -1)
        i = self.bank.flat_index(self.motion, self.frame + 1)
        if mode == "feedforward":
            return self.bank.joint_pos[i] + self.bank.feedforward[i]
        return self.bank.joint_pos[i]

    # -- the step ------------------------------------------------------------------------
    def step(self, actions: torch.Tensor):
        """Advance one policy period; returns (observations, rewards, dones, info)."""
        self.backend.set_targets(self._joint_targets(actions.detach()))
        if self.randomizer.enabled:
            due, delta = self.randomizer.pushes(self.episode_step.numpy() * self.step_dt)
            if len(due):
                self.backend.add_root_velocity(due, delta)
        self.backend.step()
        self.frame += 1
        self.episode_step += 1

        ctx, rules, terminated, time_out, rewards = self._evaluate()
        self.info.terminations = rules
        self.info.time_outs = time_out & ~terminated
        self.info.context = ctx
        self.error_sum += ctx.body_deviation
        self.error_max = torch.maximum(self.error_max, ctx.body_deviation)
        dones = terminated | time_out
        done_ids = torch.nonzero(dones).flatten()
        for env in done_ids.tolist():
            steps = int(self.episode_step[env])
            self.episode_records.append(EpisodeRecord(
                int(self.motion[env]), bool(terminated[env]),
                float(self.error_sum[env]) / max(steps, 1), float(self.error_max[env]), steps))
        if len(done_ids):
            self._reset_envs(done_ids)
            return self._observe(), rewards, dones, self.info
        return self._observations(ctx), rewards, dones, self.info

    def _joint_targets(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions → PD targets, through the per-env action delay and calibration offset."""
        actions = actions.float().clamp(-ACTION_CLIP, ACTION_CLIP)
        self.last_actions = self.actions
        self.actions = actions
        self.action_queue = torch.cat([actions[None], self.action_queue[:-1]])
        applied = self.action_queue[self.randomizer.delay, torch.arange(self.num_envs)] \
            if self.action_queue.shape[0] > 1 else actions
        offset = self.randomizer.joint_offset if self.randomizer.enabled else 0.0
        return self.action_base() + offset + self.action_scale * applied

    def _observe(self) -> dict[str, torch.Tensor]:
        """Observations of the current state (after resets moved some environments)."""
        return self._observations(self.context())

    def _evaluate(self):
        """Context, terminations, timeouts and rewards after the physics: fixed-shape torch
        maths over all environments, the part `torch.compile` fuses."""
        ctx = self.context()
        rules = terminations(ctx, self.cfg.terminations, self.end_effectors,
                             self.termination_scale)
        terminated = torch.stack(list(rules.values())).any(0)
        time_out = (self.frame >= self.bank.lengths[self.motion] - 1) | (
            self.episode_step >= self.max_episode_steps)
        return ctx, rules, terminated, time_out, self.reward(ctx, terminated)

    def reward(self, ctx: StepContext, terminated: torch.Tensor) -> torch.Tensor:
        scope = self.cfg.balance_scope
        prior_mask = ctx.is_synthetic.float() if scope == "synthetic" else torch.ones(
            self.num_envs)
        extra = {"soft_limits": self.soft_limits, "terminated": terminated,
                 "contact_threshold": self.cfg.observations.contact_threshold_n}
        total = torch.zeros(self.num_envs)
        self.info.terms, self.info.errors = {}, {}
        for term in self.terms:
            if term.sigma is not None:
                err = TRACKING[term.name](ctx, self.groups)
                value = (self.shares[term.name]
                         * torch.exp(-err / self.sigma[term.name][self.motion])).sum(-1)
                self.info.errors[term.name] = err
            else:
                value = PENALTIES[term.name](ctx, extra)
            if term.prior:
                value = value * prior_mask
            weighted = term.weight * self.step_dt * value
            self.info.terms[term.name] = weighted
            total += weighted
        return total

    def _observations(self, ctx: StepContext) -> dict[str, torch.Tensor]:
        prop = obs.proprioception(ctx, self.default_joint_pos)
        rolled = torch.cat([self.history[:, 1:], prop[:, None]], dim=1)
        # A fresh episode's history is its first observation repeated.
        self.history = torch.where(self._history_primed[:, None, None], rolled,
                                   prop[:, None].expand_as(rolled))
        self._history_primed = torch.ones_like(self._history_primed)
        steps = torch.tensor(self.cfg.command.future_steps)
        future_frame = self.frame[:, None] + steps
        motion = self.motion[:, None].expand_as(future_frame)
        i = self.bank.flat_index(motion, future_frame)
        teacher = obs.teacher(
            ctx, self.default_joint_pos, self.bank.joint_pos[i],
            self.bank.body_pos_w[i, self.anchor], self.bank.body_rot_w[i, self.anchor],
            self.randomizer.observed(), self.weight_n)
        student = torch.cat([self.history.reshape(self.num_envs, -1),
                             obs.reference_relative(ctx)], dim=-1)
        return {"teacher": teacher, "student": student}

    def close(self) -> None:
        close = getattr(self.backend, "close", None)
        if close:
            close()
