"""The deployable policy as a moving average of the trained one's weights over iterations.

On the laptop budget the frame-0 success of the raw policy swings between neighbouring
evaluations (a clip tracked end to end at one is lost 50 iterations later). Averaging the
weights of the last ~100 iterations keeps what they share: on M60d's checkpoints, windows of
five averaged checkpoints (200 iterations) tracked 2.2 of 9 clips end to end and 48 % of the
frames where the single checkpoints tracked 0.8 and 41 % (docs/experiments.md,
"Milestone 2").

torch's AveragedModel keeps the copy; the decay warms up from 0 (as TensorFlow's
ExponentialMovingAverage does) so that early iterations are not dominated by the untrained
start. The observation normaliser's statistics are averaged with the weights they belong to.
"""

from __future__ import annotations

import torch
from torch.optim.swa_utils import AveragedModel

AVERAGE_KEY = "policy_average"  # the checkpoint's entry: the averaged policy's state


class PolicyAverage:
    """An exponential moving average of a policy module, updated once per iteration."""

    def __init__(self, policy: torch.nn.Module, decay: float):
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"policy average decay must be in [0, 1), got {decay}")
        self.decay = decay

        def average(averaged: torch.Tensor, current: torch.Tensor,
                    updates: torch.Tensor | int) -> torch.Tensor:
            d = min(decay, (1.0 + float(updates)) / (10.0 + float(updates)))
            return averaged * d + current * (1.0 - d)

        self.model = AveragedModel(policy, avg_fn=average, use_buffers=True)
        self.model.eval()

    @property
    def policy(self) -> torch.nn.Module:
        """The averaged policy itself (the same class as the trained one)."""
        return self.model.module

    def update(self, policy: torch.nn.Module) -> None:
        self.model.update_parameters(policy)

    def state_dict(self) -> dict:
        return {"decay": self.decay, "updates": int(self.model.n_averaged),
                "policy": self.policy.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.model.n_averaged.fill_(int(state["updates"]))


def deployable_state(checkpoint: dict, key: str) -> dict:
    """The weights a checkpoint's user should run: the averaged policy where the run kept
    one, otherwise the trained policy's ``key`` entry (``actor_state_dict``,
    ``student_state_dict``) of its algorithm state."""
    average = checkpoint.get(AVERAGE_KEY)
    return average["policy"] if average else checkpoint["algorithm"][key]
