"""The tracking environment as rsl-rl's VecEnv (observation groups in a TensorDict)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from ams.task.env import TrackingEnv
from ams.task.mirror import TaskMirror


class EstimateDrift:
    """A state estimator's wandering error on the student's base-state entries: per env and
    entry an Ornstein-Uhlenbeck process of deviation ``sigma`` and time constant ``tau``,
    zero when an episode starts (the estimator starts on the truth)."""

    def __init__(self, columns: list[int], sigma: torch.Tensor, tau: torch.Tensor,
                 dt: float, num_envs: int, device: torch.device | str = "cpu"):
        self.columns = torch.tensor(columns, dtype=torch.long, device=device)
        self.decay = torch.exp(-dt / tau).to(device)
        self.kick = sigma.to(device) * torch.sqrt(1 - self.decay ** 2)
        self.error = torch.zeros(num_envs, len(columns), device=device)

    def advance(self, generator: torch.Generator, restarted: torch.Tensor) -> None:
        step = torch.randn(self.error.shape, generator=generator, device=self.error.device)
        self.error = torch.where(restarted[:, None], torch.zeros_like(self.error),
                                 self.error * self.decay + self.kick * step)

    def apply(self, student: torch.Tensor) -> torch.Tensor:
        out = student.clone()
        out[:, self.columns] += self.error
        return out


class RslEnv(VecEnv):
    """``groups``: the observation groups handed to rsl-rl, those its algorithm reads (all
    where None). PPO on the teacher reads one of the two: the other stored in its rollout
    and gathered for every minibatch cost ~2 % of an iteration at laptop sizes."""

    def __init__(self, env: TrackingEnv, groups: tuple[str, ...] | None = None):
        self.env = env
        self.groups = groups
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.spec.max_episode_steps
        self.device = str(env.device)
        self.cfg: dict[str, Any] = {}
        o = env.cfg.observations
        self.noise: dict[str, torch.Tensor] = {}  # half-widths per observation group
        self.drift: EstimateDrift | None = None
        if self._hands_out("student") and (o.student_noise > 0
                                           or o.student_estimate_error > 0):
            from ams.deploy.layout import estimate_error_columns, noise_widths, student_layout

            layout = student_layout(env.num_actions, o.history, o.student_future_steps,
                                    o.student_base_state)
            if o.student_noise > 0:
                self.noise["student"] = o.student_noise * torch.tensor(
                    noise_widths(layout), device=env.device)
            if o.student_estimate_error > 0 and o.student_base_state:
                columns, sigma, tau = estimate_error_columns(layout)
                self.drift = EstimateDrift(columns,
                                           o.student_estimate_error * torch.tensor(sigma),
                                           torch.tensor(tau), env.step_dt, env.num_envs,
                                           env.device)
        if self._hands_out("teacher") and o.teacher_noise > 0:
            from ams.task.observations import teacher_noise_widths

            self.noise["teacher"] = o.teacher_noise * teacher_noise_widths(
                *env.teacher_dims).to(env.device)
        self._obs = self._noisy(env.reset())
        # rsl-rl's symmetry extension hands this env to ams.task.mirror.augment.
        self.mirror = TaskMirror(env.robot, env.bodies, len(env.cfg.command.future_steps),
                                 o.history, len(o.student_future_steps), o.student_base_state)

    def _hands_out(self, group: str) -> bool:
        return self.groups is None or group in self.groups

    @property
    def episode_length_buf(self) -> torch.Tensor:  # type: ignore[override]
        return self.env.episode_step

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_step[:] = value

    def _noisy(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The observations with their measurement noise (task.observations.student_noise,
        teacher_noise), drawn from the env's generator so that a resumed run continues
        exactly; evaluation builds its own env and sees none."""
        noisy = dict(obs)
        for group, widths in self.noise.items():
            u = torch.rand(obs[group].shape, generator=self.env.generator,
                           device=obs[group].device)
            noisy[group] = obs[group] + (2 * u - 1) * widths
        if self.drift is not None:
            noisy["student"] = self.drift.apply(noisy["student"])
        return noisy

    def noise_state(self) -> dict:
        """What a resumed run needs to continue the observations' noise exactly."""
        return {"drift": self.drift.error.clone()} if self.drift is not None else {}

    def load_noise_state(self, state: dict | None) -> None:
        if self.drift is not None and state and "drift" in state:
            self.drift.error = state["drift"].clone()

    def _pack(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        if self.groups is not None:
            obs = {group: obs[group] for group in self.groups}
        return TensorDict(obs, batch_size=[self.num_envs])

    def get_observations(self) -> TensorDict:
        return self._pack(self._obs)

    def step(self, actions: torch.Tensor, alongside: Callable[[], object] | None = None):
        obs, rewards, dones, info = self.env.step(actions, alongside)
        if self.drift is not None:
            self.drift.advance(self.env.generator, dones.bool())
        obs = self._noisy(obs)
        self._obs = obs
        extras = {"time_outs": info.time_outs.float(), "log": {}}
        return self._pack(obs), rewards, dones.long(), extras
