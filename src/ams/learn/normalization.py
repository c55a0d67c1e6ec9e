"""rsl-rl's observation normaliser with its variance taken in two passes.

``EmpiricalNormalization.update`` calls ``torch.var`` over the rollout's observations once
per model and iteration. On a CPU that kernel is ~12× slower than a mean of squared
deviations (3,072 × 610 at laptop sizes: 4.5 ms against 0.4 ms on two threads, 9 ms of
each ~0.35 s iteration for actor and critic); the two-pass form agrees to float32 rounding.
Everything else is rsl-rl 5.5's update as it stands, multi-GPU merge included.
"""

from __future__ import annotations

import torch
from rsl_rl.modules.normalization import EmpiricalNormalization


def _variance(x: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
    return (x - mean).square().mean(dim=0, keepdim=True)


class TwoPassNormalization(EmpiricalNormalization):
    """The same running mean and variance, its batch variance in two passes."""

    @torch.jit.unused
    def update(self, x: torch.Tensor) -> None:
        if not self.training:
            return
        if self.until is not None and self.count >= self.until:
            return
        count_x = torch.tensor(x.shape[0], dtype=self.count.dtype, device=self.count.device)
        mean_x = torch.mean(x, dim=0, keepdim=True)
        var_x = _variance(x, mean_x)
        if torch.distributed.is_initialized():
            # The global mean first, then each rank's variance about it (as rsl-rl does).
            local_mean_x = mean_x
            torch.distributed.all_reduce(count_x)
            mean_sum_x = mean_x * x.shape[0]
            torch.distributed.all_reduce(mean_sum_x)
            mean_x = mean_sum_x / count_x
            var_sum_x = x.shape[0] * (var_x + (local_mean_x - mean_x).square())
            torch.distributed.all_reduce(var_sum_x)
            var_x = var_sum_x / count_x
        self.count += count_x
        rate = count_x / self.count
        delta_mean = mean_x - self._mean
        self._mean += rate * delta_mean
        self._var += rate * (var_x - self._var + delta_mean * (mean_x - self._mean))
        self._std = torch.sqrt(self._var)


def use_two_pass_normalization(*models: torch.nn.Module) -> None:
    """Make every rsl-rl observation normaliser inside ``models`` a TwoPassNormalization
    (same buffers and state dict, so checkpoints load either way)."""
    for model in models:
        for module in model.modules():
            if type(module) is EmpiricalNormalization:
                module.__class__ = TwoPassNormalization
