"""The per-environment episode state: one named structure the step kernels take and return.

Everything a step carries from one policy period to the next besides the simulator's own
state (which the backend holds) and what learning adapts (task/adaptive.py). Kernels never
mutate it: they return a new one, so the compiled maths stays pure.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch


@dataclass
class EpisodeState:
    motion: torch.Tensor  # (N,) long: the clip each environment follows
    frame: torch.Tensor  # (N,) long: its current frame
    episode_step: torch.Tensor  # (N,) long: policy steps since the episode began
    actions: torch.Tensor  # (N, J) the clipped action of the last step
    last_actions: torch.Tensor  # (N, J) the one before
    action_queue: torch.Tensor  # (D + 1, N, J) delayed actions, newest first
    history: torch.Tensor  # (N, H, 3J + 6) the student's proprioceptive history
    error_sum: torch.Tensor  # (N,) body position error summed over the episode, m
    error_max: torch.Tensor  # (N,) its maximum

    @classmethod
    def zeros(cls, num_envs: int, num_joints: int, queue_length: int, history: int
              ) -> EpisodeState:
        n, j = num_envs, num_joints
        return cls(motion=torch.zeros(n, dtype=torch.long),
                   frame=torch.zeros(n, dtype=torch.long),
                   episode_step=torch.zeros(n, dtype=torch.long),
                   actions=torch.zeros(n, j), last_actions=torch.zeros(n, j),
                   action_queue=torch.zeros(queue_length, n, j),
                   history=torch.zeros(n, history, 3 * j + 6),
                   error_sum=torch.zeros(n), error_max=torch.zeros(n))

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name).clone() for f in fields(self)}

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> EpisodeState:
        return cls(**{f.name: state[f.name].clone() for f in fields(cls)})
