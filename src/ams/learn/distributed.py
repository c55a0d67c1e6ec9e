"""Several processes training one policy (`torchrun --nproc_per_node K -m ams train ...`).

Each rank steps its own environments; rsl-rl averages the gradients (its ``multi_gpu``
config) after rank 0's weights were broadcast. What AMS adapts is global by nature: the
per-motion failure statistics behind adaptive sampling, the per-motion errors behind σ
shaping and the failure bins behind the start frames are summed over ranks before each
update, so every rank computes the same probabilities and σ tables, equal to what one
process computes from the pooled statistics. The frame-0 evaluation needs no exchange:
it is deterministic and every rank holds the same weights. Only rank 0 writes the run
folder. On the CPU the process group is gloo (tests run two processes here); on GPUs each
rank takes the GPU of its local rank, the networks' gradients go through NCCL and the
statistics above, kept on the host, through gloo.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import torch
import torch.distributed as dist

if TYPE_CHECKING:
    from ams.task.config import Runtime


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    local_rank: int = 0
    world_size: int = 1

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def rsl_rl_config(self) -> dict | None:
        """rsl-rl's ``multi_gpu`` entry: None for one process."""
        if not self.distributed:
            return None
        return {"global_rank": self.rank, "local_rank": self.local_rank,
                "world_size": self.world_size}


ONE_PROCESS = Ranks()


def process_group_backend(device: str) -> str:
    """gloo for host tensors; beside it NCCL for CUDA ones when the run is on GPUs."""
    return "cpu:gloo,cuda:nccl" if device.startswith("cuda") else "gloo"


def rank_runtime(runtime: Runtime, ranks: Ranks) -> Runtime:
    """Each rank of a multi-GPU run on its own GPU: "cuda" means cuda:LOCAL_RANK."""
    if ranks.distributed and runtime.device == "cuda":
        return replace(runtime, device=f"cuda:{ranks.local_rank}")
    return runtime


def from_environment(backend: str = "gloo") -> Ranks:
    """The ranks torchrun describes (WORLD_SIZE, RANK, LOCAL_RANK), the process group
    joined once; one process when WORLD_SIZE is unset."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Ranks()
    ranks = Ranks(rank=int(os.environ.get("RANK", "0")),
                  local_rank=int(os.environ.get("LOCAL_RANK", "0")), world_size=world)
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, rank=ranks.rank, world_size=world)
    return ranks


def sum_over_ranks(*tensors: torch.Tensor) -> None:
    """In place: each tensor becomes its sum over the ranks (a no-op for one process)."""
    if dist.is_available() and dist.is_initialized():
        for tensor in tensors:
            dist.all_reduce(tensor, op=dist.ReduceOp.SUM)


def max_over_ranks(*tensors: torch.Tensor) -> None:
    if dist.is_available() and dist.is_initialized():
        for tensor in tensors:
            dist.all_reduce(tensor, op=dist.ReduceOp.MAX)


def any_rank(flag: bool) -> bool:
    """True on every rank when it is true on one (a stop every rank must take together)."""
    if not (dist.is_available() and dist.is_initialized()):
        return flag
    value = torch.tensor([1.0 if flag else 0.0])
    dist.all_reduce(value, op=dist.ReduceOp.MAX)
    return bool(value.item() > 0)
