"""The task's adaptive state: everything learning changes between iterations that a step
reads. It is the one seam between ``learn/`` and the environment: adaptive sampling writes
the motion probabilities, adaptive reward shaping the σ tables, the start bins the start
frame probabilities, the curricula the termination and assist scales."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class AdaptiveState:
    sampling_probs: torch.Tensor  # (M,) motion probabilities of a reset
    sigma: dict[str, torch.Tensor]  # tracking term → (M, G) kernel widths
    start_probs: torch.Tensor  # (M, B) start-bin probabilities within each motion
    start_bin_frames: int  # frames per start bin
    # Scalars as 0-d tensors, changed in place, so a compiled step never recompiles.
    termination_scale: torch.Tensor  # widens the tracking terminations (1: the task's)
    assist_scale: torch.Tensor  # strength of the pelvis assist, if the task has one

    @classmethod
    def initial(cls, num_motions: int, sigma: dict[str, torch.Tensor], longest_clip: int
                ) -> AdaptiveState:
        """Uniform motions and start frames (one bin spanning every clip), σ as given."""
        return cls(torch.full((num_motions,), 1.0 / num_motions), sigma,
                   torch.ones(num_motions, 1), longest_clip, torch.ones(()), torch.ones(()))

    def state_dict(self) -> dict:
        return {"sampling_probs": self.sampling_probs.clone(),
                "sigma": {k: v.clone() for k, v in self.sigma.items()},
                "start_probs": self.start_probs.clone(),
                "start_bin_frames": self.start_bin_frames,
                "termination_scale": self.termination_scale.clone(),
                "assist_scale": self.assist_scale.clone()}

    def load_state_dict(self, state: dict) -> None:
        """Restore ``state_dict``'s values on this state's device (a checkpoint is saved
        from wherever the run was and read back on the host)."""
        device = self.sampling_probs.device
        self.sampling_probs = state["sampling_probs"].to(device).clone()
        for key, value in state["sigma"].items():
            self.sigma[key] = value.to(device).clone()
        self.start_probs = state["start_probs"].to(device).clone()
        self.start_bin_frames = int(state["start_bin_frames"])
        self.termination_scale.copy_(state["termination_scale"])
        self.assist_scale.copy_(state["assist_scale"])
