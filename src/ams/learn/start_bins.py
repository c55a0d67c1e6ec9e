"""Failure-aware start states within each clip (BeyondMimic's adaptive bins).

The paper's adaptive sampling chooses *which* clip an episode plays; it cannot see that a
policy dies in the same second of a clip every time (the swing foot rising into a squat,
the start of the return). Here every clip is cut into bins of ``bin_s`` seconds; each
failed episode adds to the bin of the frame it failed on (an EMA over updates), and start
frames are drawn by a mixture of uniform and failure-weighted bins, the weights spread
backwards by a decaying kernel so that episodes start a little *before* the hard part.
Pure tensors; the state is saved and resumed with the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass
class StartBinsConfig:
    bin_s: float = 0.5  # bin length, seconds
    uniform_share: float = 0.3  # of the start probability spread evenly over the clip
    ema: float = 0.8  # weight of the old failure counts at each update
    kernel_bins: int = 3  # a failure also weighs the bins this far before it ...
    kernel_decay: float = 0.6  # ... by decay**k


class StartBins:
    """Per-clip bin probabilities (M, B) of starting an episode, from where episodes fail."""

    def __init__(self, lengths: torch.Tensor, fps: float, cfg: StartBinsConfig):
        self.cfg = cfg
        self.lengths = lengths.long()
        self.bin_frames = max(1, int(round(cfg.bin_s * fps)))
        # A clip's last frame cannot start an episode (it is the timeout).
        self.num_bins = ((self.lengths - 1 + self.bin_frames - 1) // self.bin_frames).clamp(min=1)
        width = int(self.num_bins.max())
        self.valid = torch.arange(width)[None, :] < self.num_bins[:, None]  # (M, B)
        self.failures = torch.zeros(len(lengths), width, dtype=torch.float64)
        self.pending = torch.zeros_like(self.failures)  # failures since the last update

    def record(self, motion: torch.Tensor, frame: torch.Tensor) -> None:
        """Failed episodes: their motions and the frames they failed on (both (K,))."""
        if len(motion):
            bins = (frame.long() // self.bin_frames).clamp(max=self.failures.shape[1] - 1)
            self.pending.index_put_((motion.long(), bins), torch.ones(len(motion),
                                                                      dtype=torch.float64),
                                    accumulate=True)

    def update(self) -> None:
        """Fold the failures recorded since the last update into the EMA."""
        self.failures = self.cfg.ema * self.failures + (1 - self.cfg.ema) * self.pending
        self.pending.zero_()

    def probabilities(self) -> torch.Tensor:
        """(M, B) start probabilities, each row summing to 1 over the clip's bins."""
        spread = self.failures.clone()
        for k in range(1, self.cfg.kernel_bins + 1):
            spread[:, :-k] += self.cfg.kernel_decay ** k * self.failures[:, k:]
        spread = spread * self.valid
        uniform = self.valid / self.num_bins[:, None]
        total = spread.sum(1, keepdim=True)
        weighted = torch.where(total > 0, spread / total.clamp(min=1e-12), uniform)
        share = self.cfg.uniform_share
        return ((share * uniform + (1 - share) * weighted) * self.valid).float()

    def entropy(self) -> float:
        """Mean normalised entropy of the rows (1: uniform), for the logs."""
        p = self.probabilities().double()
        h = -(p * p.clamp(min=1e-12).log()).sum(1)
        norm = self.num_bins.double().clamp(min=2).log()
        return float((h / norm).mean()) if math.isfinite(float(h.sum())) else 1.0

    def state_dict(self) -> dict:
        return {"failures": self.failures.clone(), "pending": self.pending.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.failures = state["failures"].clone()
        self.pending = state["pending"].clone()
