"""The tracking environment: N robots each following a clip of the library.

One step: actions → PD targets (default pose + scale·a, with per-env delay and calibration
offsets) → physics → rewards and terminations against the reference at the new frame →
reset of finished environments (reference state initialisation) → observations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ams.motion.clip import Clip
from ams.robot import Robot
from ams.robot.dynamics import GRAVITY
from ams.robot.g1 import soft_limits
from ams.robot.support import sole
from ams.sim import MujocoCpuBackend
from ams.sim.backend import SimBackend
from ams.task import kernels
from ams.task import observations as obs
from ams.task.adaptive import AdaptiveState
from ams.task.config import TaskConfig
from ams.task.context import StepContext
from ams.task.motions import MotionBank
from ams.task.randomization import NUM_OBSERVED, Randomizer
from ams.task.rewards import TERM_GROUPS, check_terms
from ams.torch_compile import compiled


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
    end_frame: int = 0  # the clip frame it ended on (where it failed, if it failed)


@dataclass
class StepInfo:
    terms: dict[str, torch.Tensor] = field(default_factory=dict)  # weighted, per env
    errors: dict[str, torch.Tensor] = field(default_factory=dict)  # (N, G) tracking errors
    terminations: dict[str, torch.Tensor] = field(default_factory=dict)
    time_outs: torch.Tensor | None = None
    context: StepContext | None = None  # the step's state before any reset (for evaluation)
    qpos: np.ndarray | None = None  # (N, nq) MuJoCo positions before any reset (evaluation)
    # The same terms and errors packed (Evaluation.term_means / errors_packed): a training
    # loop that logs every step reads these, one tensor each, not a dict of small ones.
    term_means: torch.Tensor | None = None
    errors_packed: torch.Tensor | None = None


class TrackingEnv:
    """Batched motion tracking on the G1, torch in and out."""

    def __init__(self, cfg: TaskConfig, robot: Robot, clips: list[Clip], num_envs: int,
                 seed: int = 0, backend: SimBackend | None = None):
        check_terms(cfg.rewards)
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
        self.bank = MotionBank(clips, robot, self.bodies, fps=1.0 / self.step_dt,
                               feedforward=cfg.command.action_offset == "feedforward")
        self.num_motions = self.bank.num_motions
        self.num_actions = robot.num_dof
        self.default_joint_pos = torch.tensor(robot.default_joint_pos, dtype=torch.float32)
        self.action_scale = torch.tensor(cfg.command.action_scale * robot.effort_limit / robot.kp,
                                         dtype=torch.float32)
        self.joint_limits = torch.tensor(robot.joint_limits, dtype=torch.float32)
        self.soft_limits = torch.tensor(soft_limits(robot.joint_limits,
                                                    cfg.command.soft_limit_factor),
                                        dtype=torch.float32)
        self.weight_n = float(robot.mass_kg * GRAVITY)
        masks = self._body_groups()
        # Group means for the error functions; each tracking term's group shares f_g.
        self.groups = {k: m / m.sum(dim=1, keepdim=True) for k, m in masks.items()}
        self.terms = [t for t in cfg.rewards if not (t.prior and cfg.balance_scope == "none")]
        tracking = [t for t in self.terms if t.sigma is not None]
        self.shares = {}
        for t in tracking:
            mask = masks[TERM_GROUPS.get(t.name, "one")]
            self.shares[t.name] = mask.sum(1) / mask.sum()
        sigma = {t.name: torch.full((self.num_motions, len(self.shares[t.name])),
                                    float(t.sigma)) for t in tracking}
        # What learning adapts (task/adaptive.py); learn/ changes nothing else of the env.
        self.adaptive = AdaptiveState.initial(self.num_motions, sigma,
                                              int(self.bank.lengths.max()))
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
        self.error_sum = torch.zeros(n)
        self.error_max = torch.zeros(n)
        self.episode_records: list[EpisodeRecord] = []
        self.max_episode_steps = int(round(cfg.command.max_episode_s / self.step_dt))
        self.info = StepInfo()
        # Put each step's StepContext (pre-reset state) in ``info.context``: evaluation
        # reads it; training does not need it.
        self.keep_context = False
        # Seconds spent inside the physics (backend.step), summed; the trainer reads and
        # resets it each iteration to split its time between physics, task maths and policy.
        self.physics_s = 0.0
        self.spec = kernels.StepSpec(
            cfg=cfg, bank=self.bank, state_from=self.backend.state_from,
            body_index=self.body_index, anchor=self.anchor, feet=tuple(self.feet),
            foot_sites_local=self.foot_sites_local, end_effectors=tuple(self.end_effectors),
            sole_centre_local=torch.tensor(sole(robot).centre, dtype=torch.float32),
            sole_half=torch.tensor(sole(robot).half_size, dtype=torch.float32),
            default_joint_pos=self.default_joint_pos, action_scale=self.action_scale,
            joint_limits=self.joint_limits, soft_limits=self.soft_limits,
            weight_n=self.weight_n, step_dt=self.step_dt,
            max_episode_steps=self.max_episode_steps, terms=tuple(self.terms),
            groups=self.groups, shares=self.shares,
            future_steps=torch.tensor(cfg.command.future_steps),
            delayed=self.action_queue.shape[0] > 1, randomized=self.randomizer.enabled)
        wrap = compiled if cfg.compile else (lambda fn: fn)
        self._joint_targets = wrap(kernels.joint_targets)
        self._evaluate = wrap(kernels.evaluate)
        self._observe_kernel = wrap(kernels.observe)
        self._restart = wrap(kernels.restart)
        self._assist = wrap(kernels.assist_wrench) if cfg.assist else None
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
        return self._observe(self._reset_envs(torch.arange(self.num_envs)))

    def _reset_envs(self, ids: torch.Tensor) -> torch.Tensor:
        """Reference state initialisation: a motion by sampling probability, a start frame
        uniformly over the clip. Draws for every row, keeps the ``ids`` ones (fixed shapes
        for the compiled maths); returns the mask of reset environments."""
        adaptive = self.adaptive
        motion = torch.multinomial(adaptive.sampling_probs, self.num_envs, replacement=True,
                                   generator=self.generator)
        u = torch.rand(2, self.num_envs, generator=self.generator)
        frame = self.bank.start_frame(motion, u[0], u[1], adaptive.start_probs,
                                      adaptive.start_bin_frames)
        return self._start(ids, motion, frame)

    def reset_to(self, ids: torch.Tensor, motion: torch.Tensor, frame: torch.Tensor
                 ) -> dict[str, torch.Tensor]:
        """Start the given environments on (motion, frame), e.g. frame 0 for evaluation;
        returns the observations of all environments."""
        full_motion, full_frame = self.motion.clone(), self.frame.clone()
        full_motion[ids], full_frame[ids] = motion, frame
        return self._observe(self._start(ids, full_motion, full_frame))

    def _start(self, ids: torch.Tensor, motion: torch.Tensor, frame: torch.Tensor
               ) -> torch.Tensor:
        """Put the ``ids`` environments on rows ``ids`` of (motion, frame) (N,)."""
        fresh = torch.zeros(self.num_envs, dtype=torch.bool)
        fresh[ids] = True
        uniform = torch.rand(self.num_envs, 2 + self.num_actions, generator=self.generator)
        (qpos, qvel, self.motion, self.frame, self.actions, self.last_actions,
         self.action_queue, self.error_sum, self.error_max) = self._restart(
            self.spec, fresh, motion, frame, uniform, self.motion, self.frame, self.actions,
            self.last_actions, self.action_queue, self.error_sum, self.error_max)
        self.episode_step = torch.where(fresh, torch.zeros_like(self.episode_step),
                                        self.episode_step)
        self._reset_simulation(ids.numpy(), qpos, qvel)
        return fresh

    def _reset_simulation(self, env_ids: np.ndarray, qpos: torch.Tensor, qvel: torch.Tensor
                          ) -> None:
        """New episode parameters and the (N, ·) restart state's ``env_ids`` rows."""
        if self.randomizer.enabled:
            self.backend.set_model_params(env_ids, self.randomizer.sample(env_ids))
        self.backend.reset(env_ids, qpos.numpy()[env_ids], qvel.numpy()[env_ids])

    def context(self) -> StepContext:
        return kernels.context(self.spec, self.backend.raw, self.motion, self.frame,
                               self.actions, self.last_actions)

    # -- the step ------------------------------------------------------------------------
    def step(self, actions: torch.Tensor):
        """Advance one policy period; returns (observations, rewards, dones, info)."""
        targets, clipped, self.action_queue = self._joint_targets(
            self.spec, actions.detach(), self.action_queue, self.randomizer.delay,
            self.randomizer.joint_offset, self.motion, self.frame)
        self.last_actions, self.actions = self.actions, clipped
        self.backend.set_targets(targets)
        if self._assist is not None:
            self.backend.set_root_wrench(self._assist(
                self.spec, self.backend.raw, self.motion, self.frame,
                self.adaptive.assist_scale).numpy())
        if self.randomizer.enabled:
            due, delta = self.randomizer.pushes(self.episode_step.numpy() * self.step_dt)
            if len(due):
                self.backend.add_root_velocity(due, delta)
        tick = time.perf_counter()
        self.backend.step()
        self.physics_s += time.perf_counter() - tick
        if self.keep_context:  # before this step's resets overwrite it
            self.info.qpos = self.backend.qpos.copy()
        adaptive = self.adaptive
        proposal = torch.multinomial(adaptive.sampling_probs, self.num_envs, replacement=True,
                                     generator=self.generator)
        draws = torch.rand(self.num_envs, 4 + self.num_actions, generator=self.generator)
        out = self._evaluate(
            self.spec, self.backend.raw, self.motion, self.frame, self.episode_step,
            self.actions, self.last_actions, self.action_queue, adaptive.sigma,
            adaptive.termination_scale, self.error_sum, self.error_max, proposal,
            adaptive.start_probs, adaptive.start_bin_frames, draws,
            self.keep_context)
        info = self.info
        info.terms, info.errors, info.terminations = out.terms, out.errors, out.rules
        info.time_outs = out.time_out
        info.context = out.context
        info.term_means, info.errors_packed = out.term_means, out.errors_packed
        (qpos, qvel, self.motion, self.frame, self.actions, self.last_actions,
         self.action_queue, self.error_sum, self.error_max) = out.restarted
        self.episode_step = out.episode_step
        done_ids = torch.nonzero(out.dones).flatten()
        if len(done_ids):
            for motion, failed, error_sum, error_max, steps, end in \
                    out.finished[done_ids].tolist():
                self.episode_records.append(EpisodeRecord(
                    int(motion), bool(failed), error_sum / max(steps, 1), error_max,
                    int(steps), int(end)))
            self._reset_simulation(done_ids.numpy(), qpos, qvel)
        return self._observe(out.dones), out.rewards, out.dones, info

    def take_finished(self) -> list[EpisodeRecord]:
        """The episodes finished since the last call (for adaptive learning and logs)."""
        finished, self.episode_records = self.episode_records, []
        return finished

    def _observe(self, fresh: torch.Tensor) -> dict[str, torch.Tensor]:
        """Observations of the current state after the ``fresh`` environments were reset."""
        observed, self.history = self._observe_kernel(
            self.spec, self.backend.raw, self.motion, self.frame, self.actions,
            self.last_actions, self.history, fresh, self.randomizer.observed())
        return observed

    def reward(self, ctx: StepContext, terminated: torch.Tensor) -> torch.Tensor:
        """The weighted reward of a context (its terms and errors land in ``info``)."""
        total, self.info.terms, self.info.errors = kernels.rewards(
            self.spec, ctx, terminated, self.adaptive.sigma, self.motion)
        return total

    # -- exact resume ---------------------------------------------------------------------
    _EPISODE_FIELDS = ("motion", "frame", "episode_step", "actions", "last_actions",
                       "action_queue", "history", "error_sum", "error_max")

    def state_dict(self) -> dict:
        """Everything a step reads that is not config: robots mid-episode, episode buffers,
        random generators, the randomisation drawn. A run resumed from it continues exactly."""
        return {"backend": self.backend.state_dict(), "randomizer": self.randomizer.state_dict(),
                "generator": self.generator.get_state(), "adaptive": self.adaptive.state_dict(),
                **{k: getattr(self, k).clone() for k in self._EPISODE_FIELDS}}

    def load_state_dict(self, state: dict) -> None:
        for key in self._EPISODE_FIELDS:
            setattr(self, key, state[key].clone())
        self.generator.set_state(state["generator"])
        adaptive = state.get("adaptive")
        if adaptive is None:  # a checkpoint from before the adaptive state had its own home
            adaptive = self.adaptive.state_dict() | {
                k: state[k] for k in ("sampling_probs", "start_probs", "termination_scale",
                                      "assist_scale") if k in state}
        self.adaptive.load_state_dict(adaptive)
        self.randomizer.load_state_dict(state["randomizer"])
        if self.randomizer.enabled:
            self.backend.set_model_params(np.arange(self.num_envs), self.randomizer.params)
        self.backend.load_state_dict(state["backend"])

    def close(self) -> None:
        close = getattr(self.backend, "close", None)
        if close:
            close()
