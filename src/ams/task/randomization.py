"""Domain randomisation: physical parameters per episode, pushes, calibration and delay.

Everything sampled is kept per environment so the teacher can observe it and a run can save
it. Model parameters need a model copy per environment (``per_env_models``).
"""

from __future__ import annotations

import numpy as np
import torch

from ams.sim.backend import ModelParams
from ams.task.config import RandomizationConfig

NUM_OBSERVED = 8  # friction, mean mass scale, torso CoM offset (3), mean kp, mean kd, delay


class Randomizer:
    def __init__(self, cfg: RandomizationConfig, num_envs: int, num_bodies: int,
                 num_joints: int, torso: int, seed: int, device: torch.device | str = "cpu"):
        self.cfg = cfg
        self.device = torch.device(device)  # where the step reads delay, offsets, summary
        self.rng = np.random.default_rng(seed)
        self.num_bodies, self.num_joints, self.torso = num_bodies, num_joints, torso
        self.params = ModelParams(
            friction_scale=np.ones(num_envs), mass_scale=np.ones((num_envs, num_bodies)),
            com_offset=np.zeros((num_envs, num_bodies, 3)),
            kp_scale=np.ones((num_envs, num_joints)), kd_scale=np.ones((num_envs, num_joints)))
        self.joint_offset = torch.zeros(num_envs, num_joints, device=self.device)
        self.delay = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.next_push = np.full(num_envs, np.inf)
        self._observed: torch.Tensor | None = None  # rebuilt only after sample()

    @property
    def enabled(self) -> bool:
        return self.cfg.enabled

    def sample(self, env_ids: np.ndarray) -> ModelParams:
        """New parameters for the environments being reset."""
        self._observed = None
        cfg, rng, n = self.cfg, self.rng, len(env_ids)
        p = self.params
        p.friction_scale[env_ids] = rng.uniform(*cfg.friction, n)
        p.mass_scale[env_ids] = rng.uniform(*cfg.mass_scale, (n, self.num_bodies))
        offset = np.zeros((n, self.num_bodies, 3))
        offset[:, self.torso] = rng.uniform(-cfg.com_offset, cfg.com_offset, (n, 3))
        p.com_offset[env_ids] = offset
        p.kp_scale[env_ids] = rng.uniform(*cfg.kp_scale, (n, self.num_joints))
        p.kd_scale[env_ids] = rng.uniform(*cfg.kd_scale, (n, self.num_joints))
        ids = torch.as_tensor(env_ids, device=self.device)
        self.joint_offset[ids] = torch.from_numpy(rng.uniform(
            -cfg.joint_offset, cfg.joint_offset, (n, self.num_joints))).float().to(self.device)
        low, high = cfg.action_delay_steps
        self.delay[ids] = torch.from_numpy(rng.integers(low, high + 1, n)).to(self.device)
        self.next_push[env_ids] = self._push_after(n)
        return ModelParams(p.friction_scale[env_ids], p.mass_scale[env_ids],
                           p.com_offset[env_ids], p.kp_scale[env_ids], p.kd_scale[env_ids])

    def _push_after(self, n: int) -> np.ndarray:
        return self.rng.uniform(*self.cfg.push_interval_s, n)

    def pushes(self, elapsed_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Environments due for a push now and their root velocity changes (n, 6)."""
        due = np.flatnonzero(elapsed_s >= self.next_push)
        if len(due) == 0:
            return due, np.zeros((0, 6))
        vx, vy, vz = self.cfg.push_velocity
        w = self.cfg.push_angular
        delta = self.rng.uniform([-vx, -vy, -vz, -w, -w, -w], [vx, vy, vz, w, w, w],
                                 (len(due), 6))
        self.next_push[due] = elapsed_s[due] + self._push_after(len(due))
        return due, delta

    def state_dict(self) -> dict:
        p = self.params
        return {"rng": self.rng.bit_generator.state,
                **{f"params.{k}": torch.from_numpy(getattr(p, k).copy()) for k in
                   ("friction_scale", "mass_scale", "com_offset", "kp_scale", "kd_scale")},
                "joint_offset": self.joint_offset.cpu().clone(), "delay": self.delay.cpu().clone(),
                "next_push": torch.from_numpy(self.next_push.copy())}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        for key in ("friction_scale", "mass_scale", "com_offset", "kp_scale", "kd_scale"):
            getattr(self.params, key)[:] = state[f"params.{key}"].numpy()
        self.joint_offset[:] = state["joint_offset"].to(self.device)
        self.delay[:] = state["delay"].to(self.device)
        self.next_push[:] = state["next_push"].numpy()
        self._observed = None

    def observed(self) -> torch.Tensor:
        """(N, NUM_OBSERVED + J) summary of each episode's randomisation for the teacher;
        it changes only when parameters are sampled, so it is built once per sample."""
        if self._observed is None:
            p = self.params
            summary = np.concatenate([
                p.friction_scale[:, None], p.mass_scale.mean(1, keepdims=True),
                p.com_offset[:, self.torso], p.kp_scale.mean(1, keepdims=True),
                p.kd_scale.mean(1, keepdims=True), self.delay.cpu().numpy()[:, None],
            ], axis=1)
            self._observed = torch.cat([torch.from_numpy(summary).float().to(self.device),
                                        self.joint_offset], dim=1)
        return self._observed
