"""The tracking environment: N robots each following a clip of the library.

One step: actions → PD targets (default pose + scale·a, with per-env delay and calibration
offsets) → physics → rewards and terminations against the reference at the new frame →
reset of finished environments (reference state initialisation) → observations.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from ams.errors import AmsError
from ams.motion.clip import Clip
from ams.robot import Robot
from ams.robot.model import with_stiff_joint_limits
from ams.sim import make_backend
from ams.sim.backend import SimBackend
from ams.task import kernels
from ams.task import observations as obs
from ams.task.adaptive import AdaptiveState
from ams.task.config import Runtime, TaskConfig
from ams.task.context import StepContext
from ams.task.device import to_device
from ams.task.episode import EpisodeState
from ams.task.motions import MotionBank
from ams.task.randomization import NUM_OBSERVED, Randomizer
from ams.task.rewards import check_terms
from ams.task.spec import build_spec, tracked_bodies
from ams.task.terminations import fired_names
from ams.torch_compile import compiled


@dataclass
class EpisodeRecord:
    """One finished episode, for adaptive sampling and logging."""

    motion: int
    failed: bool
    mean_error: float  # mean body position error over the episode, m
    max_error: float
    frames: int
    end_frame: int = 0  # the clip frame it ended on (where it failed, if it failed)
    ended_by: tuple[str, ...] = ()  # the termination rules that fired (none: a time-out)


@dataclass
class StepInfo:
    terms: dict[str, torch.Tensor] = field(default_factory=dict)  # weighted, per env
    errors: dict[str, torch.Tensor] = field(default_factory=dict)  # (N, G) tracking errors
    terminations: dict[str, torch.Tensor] = field(default_factory=dict)
    time_outs: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.bool))
    context: StepContext | None = None  # the step's state before any reset (for evaluation)
    qpos: np.ndarray | None = None  # (N, nq) MuJoCo positions before any reset (evaluation)
    # The same terms and errors packed (Evaluation.term_means / errors_packed): a training
    # loop that logs every step reads these, one tensor each, not a dict of small ones.
    term_means: torch.Tensor = field(default_factory=lambda: torch.zeros(0))
    errors_packed: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 0))


class TrackingEnv:
    """Batched motion tracking on the G1, torch in and out."""

    def __init__(self, cfg: TaskConfig, robot: Robot, clips: list[Clip], num_envs: int,
                 seed: int = 0, backend: SimBackend | None = None,
                 runtime: Runtime | None = None):
        check_terms(cfg.rewards)
        if cfg.command.latency_substeps[1] >= cfg.decimation:
            raise AmsError(f"task.command.latency_substeps {list(cfg.command.latency_substeps)}"
                           f": a latency of a whole period ({cfg.decimation} substeps) or "
                           "more is the randomiser's action delay (action_delay_steps)")
        runtime = runtime or Runtime()
        if cfg.stiff_joint_limits:
            robot = with_stiff_joint_limits(robot)
        self.cfg, self.robot, self.num_envs = cfg, robot, num_envs
        self.backend = backend or make_backend(
            runtime.backend, robot, num_envs, decimation=cfg.decimation,
            per_env_models=cfg.randomization.enabled, threads=runtime.threads,
            device=runtime.device)
        # The task's tensors live where the simulator's state does (task/device.py).
        self.device = self.backend.raw[0].device
        self.generator = torch.Generator(self.device).manual_seed(seed)
        self.step_dt = self.backend.step_dt
        self.bodies = tracked_bodies(robot)
        self.bank = MotionBank(clips, robot, self.bodies, fps=1.0 / self.step_dt,
                               feedforward=cfg.command.action_offset == "feedforward"
                               ).to(self.device)
        self.num_motions = self.bank.num_motions
        self.num_actions = robot.num_dof
        self.randomizer = Randomizer(cfg.randomization, num_envs, len(robot.body_names),
                                     robot.num_dof, robot.body_index("torso_link"), seed,
                                     device=self.device)
        max_delay = cfg.randomization.action_delay_steps[1] if cfg.randomization.enabled else 0
        # The constants the kernels read (task/spec.py).
        self.spec = to_device(build_spec(
            cfg, robot, self.bank, self.bodies, self.backend.state_from, self.step_dt,
            delayed=max_delay > 0, randomized=self.randomizer.enabled), self.device)
        # What learning adapts (task/adaptive.py); learn/ changes nothing else of the env.
        self.adaptive = to_device(AdaptiveState.initial(
            self.num_motions, self.spec.initial_sigma(), int(self.bank.lengths.max())),
            self.device)
        # What each step carries to the next (task/episode.py); the kernels return a new one.
        self.episode = to_device(EpisodeState.zeros(num_envs, robot.num_dof, max_delay + 1,
                                                    cfg.observations.history), self.device)
        self.episode_records: list[EpisodeRecord] = []
        self.info = StepInfo()
        # Put each step's StepContext (pre-reset state) in ``info.context``: evaluation
        # reads it; training does not need it.
        self.keep_context = False
        # Compute the rewards (training); evaluation judges by the failure rule alone and
        # turns this off (with keep_context), its rewards and terms then zero and empty.
        self.score = True
        # Seconds spent inside the physics (backend.step), summed; the trainer reads and
        # resets it each iteration to split its time between physics, task maths and policy.
        self.physics_s = 0.0
        wrap = compiled if runtime.compile else (lambda fn: fn)
        self._joint_targets = wrap(kernels.joint_targets)
        self._evaluate = wrap(kernels.evaluate)
        self._observe_kernel = wrap(kernels.observe)
        self._restart = wrap(kernels.restart)
        self._assist = wrap(kernels.assist_wrench) if cfg.assist else None
        self.reset()

    @property
    def teacher_dims(self) -> tuple[int, int, int, int]:
        """Joints, tracked bodies, look-ahead steps and randomisation entries: what the
        teacher's vector is made of (task/observations.py teacher_size)."""
        return (self.num_actions, len(self.bodies), len(self.cfg.command.future_steps),
                NUM_OBSERVED + self.num_actions)

    @property
    def teacher_obs_size(self) -> int:
        return obs.teacher_size(*self.teacher_dims)

    @property
    def student_obs_size(self) -> int:
        o = self.cfg.observations
        return obs.student_size(self.num_actions, o.history, len(o.student_future_steps),
                                o.student_base_state)

    # The episode's per-env clip and frame, read by evaluation, learning and tests.
    @property
    def motion(self) -> torch.Tensor:
        return self.episode.motion

    @property
    def frame(self) -> torch.Tensor:
        return self.episode.frame

    @property
    def episode_step(self) -> torch.Tensor:
        return self.episode.episode_step

    # -- episode control -----------------------------------------------------------------
    def reset(self) -> dict[str, torch.Tensor]:
        return self._observe(self._reset_envs(torch.arange(self.num_envs,
                                                           device=self.device)))

    def _reset_envs(self, ids: torch.Tensor) -> torch.Tensor:
        """Reference state initialisation: a motion by sampling probability, a start frame
        uniformly over the clip. Draws for every row, keeps the ``ids`` ones (fixed shapes
        for the compiled maths); returns the mask of reset environments."""
        adaptive = self.adaptive
        motion = torch.multinomial(adaptive.sampling_probs, self.num_envs, replacement=True,
                                   generator=self.generator)
        u = torch.rand(2, self.num_envs, generator=self.generator, device=self.device)
        frame, at_rest = kernels.start_frame(self.spec, motion, u[0], u[1], adaptive)
        return self._start(ids, motion, frame, at_rest)

    def reset_to(self, ids: torch.Tensor, motion: torch.Tensor, frame: torch.Tensor,
                 at_rest: bool = False) -> dict[str, torch.Tensor]:
        """Start the given environments on (motion, frame), e.g. frame 0 for evaluation,
        moving as the reference does or ``at_rest``; returns the observations of all
        environments."""
        dev = self.device
        ids = torch.as_tensor(ids, device=dev)
        full_motion, full_frame = self.episode.motion.clone(), self.episode.frame.clone()
        full_motion[ids] = torch.as_tensor(motion, device=dev)
        full_frame[ids] = torch.as_tensor(frame, device=dev)
        rest = torch.full((self.num_envs,), at_rest, dtype=torch.bool, device=dev)
        return self._observe(self._start(ids, full_motion, full_frame, rest))

    def _start(self, ids: torch.Tensor, motion: torch.Tensor, frame: torch.Tensor,
               at_rest: torch.Tensor) -> torch.Tensor:
        """Put the ``ids`` environments (on the env's device) on rows ``ids`` of
        (motion, frame, at_rest) (N,)."""
        fresh = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        fresh[ids] = True
        uniform = torch.rand(self.num_envs, 2 + self.num_actions, generator=self.generator,
                             device=self.device)
        restarted = self._restart(self.spec, fresh, motion, frame, uniform, self.episode,
                                  at_rest)
        self.episode = restarted.episode
        self._reset_simulation(ids.cpu().numpy(), restarted.qpos, restarted.qvel)
        return fresh

    def _reset_simulation(self, env_ids: np.ndarray, qpos: torch.Tensor, qvel: torch.Tensor
                          ) -> None:
        """New episode parameters and the (N, ·) restart state's ``env_ids`` rows."""
        if self.randomizer.enabled:
            self.backend.set_model_params(env_ids, self.randomizer.sample(env_ids))
        low, high = self.cfg.command.latency_substeps
        if high > 0:  # no draw without it: runs without latency keep their random streams
            latency = torch.randint(low, high + 1, (len(env_ids),), generator=self.generator,
                                    device=self.device)
            self.backend.set_command_latency(env_ids, latency.cpu().numpy())
        self.backend.reset(env_ids, qpos.cpu().numpy()[env_ids], qvel.cpu().numpy()[env_ids])

    def context(self) -> StepContext:
        return kernels.context(self.spec, self.backend.raw, self.episode)

    # -- the step ------------------------------------------------------------------------
    def step(self, actions: torch.Tensor, alongside: Callable[[], object] | None = None):
        """Advance one policy period; returns (observations, rewards, dones, info).
        ``alongside``: the caller's work that needs neither the physics' result nor its
        state (the policy's value estimate), run while the physics steps (SimBackend.step)."""
        commanded = self._joint_targets(self.spec, actions.detach(), self.episode,
                                        self.randomizer.delay, self.randomizer.joint_offset)
        self.episode = commanded.episode
        self.backend.set_targets(commanded.targets)
        if self._assist is not None:
            self.backend.set_root_wrench(self._assist(
                self.spec, self.backend.raw, self.episode, self.adaptive.assist_scale
            ).cpu().numpy())
        if self.randomizer.enabled:
            due, delta = self.randomizer.pushes(self.episode.episode_step.cpu().numpy()
                                                * self.step_dt)
            if len(due):
                self.backend.add_root_velocity(due, delta)
        tick = time.perf_counter()
        self.backend.step(alongside)
        self.physics_s += time.perf_counter() - tick
        # Before this step's resets overwrite it.
        qpos = self.backend.qpos.copy() if self.keep_context else None
        adaptive = self.adaptive
        proposal = torch.multinomial(adaptive.sampling_probs, self.num_envs, replacement=True,
                                     generator=self.generator)
        draws = torch.rand(self.num_envs, 4 + self.num_actions, generator=self.generator,
                           device=self.device)
        out = self._evaluate(self.spec, self.backend.raw, self.episode, adaptive, proposal,
                             draws, self.keep_context, self.score)
        # A new StepInfo each step: one handed out earlier keeps describing its own step.
        info = self.info = StepInfo(
            terms=out.terms, errors=out.errors, terminations=out.rules, time_outs=out.time_out,
            context=out.context, qpos=qpos, term_means=out.term_means,
            errors_packed=out.errors_packed)
        self.episode = out.restart.episode
        done_ids = torch.nonzero(out.dones).flatten()
        if len(done_ids):
            for motion, failed, error_sum, error_max, steps, end, fired in \
                    out.finished[done_ids].tolist():
                self.episode_records.append(EpisodeRecord(
                    int(motion), bool(failed), error_sum / max(steps, 1), error_max,
                    int(steps), int(end), fired_names(fired)))
            self._reset_simulation(done_ids.cpu().numpy(), out.restart.qpos,
                                   out.restart.qvel)
        # Nothing reset: the step's context (kept for evaluation) is the state to observe.
        unchanged = out.context if not len(done_ids) else None
        return self._observe(out.dones, unchanged), out.rewards, out.dones, info

    def take_finished(self) -> list[EpisodeRecord]:
        """The episodes finished since the last call (for adaptive learning and logs)."""
        finished, self.episode_records = self.episode_records, []
        return finished

    def _observe(self, fresh: torch.Tensor, ctx: StepContext | None = None
                 ) -> dict[str, torch.Tensor]:
        """Observations of the current state after the ``fresh`` environments were reset;
        ``ctx``: that state's context when the caller already has it (not built again)."""
        randomization = self.randomizer.observed()
        observed = self._observe_kernel(self.spec, self.backend.raw, self.episode, fresh,
                                        randomization) if ctx is None else \
            kernels.observations(self.spec, ctx, self.episode, fresh, randomization)
        self.episode.history = observed.history
        return observed.observations

    def reward(self, ctx: StepContext, terminated: torch.Tensor) -> torch.Tensor:
        """The weighted reward of a context (its terms and errors land in ``info``)."""
        scored = kernels.rewards(self.spec, ctx, terminated, self.adaptive.sigma,
                                 self.episode.motion)
        self.info.terms, self.info.errors = scored.terms, scored.errors
        return scored.total

    # -- exact resume ---------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything a step reads that is not config: robots mid-episode, episode buffers,
        random generators, the randomisation drawn. A run resumed from it continues exactly."""
        return {"backend": self.backend.state_dict(), "randomizer": self.randomizer.state_dict(),
                "generator": self.generator.get_state(), "adaptive": self.adaptive.state_dict(),
                **self.episode.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.episode = to_device(EpisodeState.from_state_dict(state), self.device)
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
