"""Adaptive reward shaping (paper Sec. III-D): one σ per motion and body-part group,
moved by EMA towards the error seen in that motion, σ ← (1 − α)σ + α·err, within bounds
relative to the preset's σ (PBHC keeps one global σ per term; AMS keeps them per motion)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class RewardShapingConfig:
    interval: int = 10  # iterations between updates
    alpha: float = 0.1  # EMA rate
    min_scale: float = 0.05  # σ stays within [min_scale, max_scale] × the preset's σ
    max_scale: float = 1.0


class ErrorTable:
    """Running sums of each tracking term's error per (motion, group)."""

    def __init__(self, shapes: dict[str, tuple[int, int]]):
        self.sums = {k: torch.zeros(shape, dtype=torch.float64) for k, shape in shapes.items()}
        self.counts = torch.zeros(next(iter(shapes.values()))[0] if shapes else 0,
                                  dtype=torch.float64)

    def add(self, motion: torch.Tensor, errors: dict[str, torch.Tensor]) -> None:
        for name, err in errors.items():
            if name in self.sums:
                self.sums[name].index_add_(0, motion, err.double())
        self.counts.index_add_(0, motion, torch.ones_like(motion, dtype=torch.float64))

    def means(self) -> dict[str, torch.Tensor]:
        return {k: v / self.counts.clamp(min=1)[:, None] for k, v in self.sums.items()}

    def clear(self) -> None:
        for value in self.sums.values():
            value.zero_()
        self.counts.zero_()

    def state_dict(self) -> dict:
        return {"sums": {k: v.clone() for k, v in self.sums.items()}, "counts": self.counts.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.sums = {k: v.clone() for k, v in state["sums"].items()}
        self.counts = state["counts"].clone()


def update_sigma(sigma: dict[str, torch.Tensor], defaults: dict[str, float], table: ErrorTable,
                 cfg: RewardShapingConfig) -> None:
    """EMA step in place for every (motion, group) seen since the last update."""
    seen = table.counts > 0
    for name, mean in table.means().items():
        if name not in sigma:
            continue
        device = sigma[name].device  # the env's (the table is kept on the host)
        new = (1 - cfg.alpha) * sigma[name].double() + cfg.alpha * mean.to(device)
        new = new.clamp(cfg.min_scale * defaults[name], cfg.max_scale * defaults[name])
        rows = seen.to(device)
        sigma[name][rows] = new[rows].float()
