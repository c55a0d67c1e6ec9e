"""torchrun on the CPU (gloo, two processes): one policy, global adaptive state."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ams.learn.adaptive_sampling import AdaptiveSamplingConfig, MotionOutcomes, update_probabilities
from ams.learn.reward_shaping import ErrorTable, RewardShapingConfig, update_sigma
from ams.task.config import task_preset

pytestmark = pytest.mark.slow  # two processes, each building and training a teacher


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_two_ranks_train_one_policy_with_pooled_adaptive_statistics(tmp_path):
    worker = Path(__file__).with_name("distributed_worker.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
         "--master_addr", "127.0.0.1", "--master_port", str(_free_port()), str(worker),
         str(tmp_path)], capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    for key, value in ranks[0]["weights"].items():  # gradients averaged: one policy
        torch.testing.assert_close(ranks[1]["weights"][key], value, rtol=0, atol=0)
    torch.testing.assert_close(ranks[1]["probs"], ranks[0]["probs"], rtol=0, atol=0)
    for name, table in ranks[0]["sigma"].items():
        torch.testing.assert_close(ranks[1]["sigma"][name], table, rtol=0, atol=0)
    # The ranks saw different episodes, and the update is what one process computes from
    # their pooled statistics.
    local = [r["before"] for r in ranks]
    assert not torch.equal(local[0]["error_sums"]["body_pos"], local[1]["error_sums"]["body_pos"])
    pooled = MotionOutcomes(2)
    for key in ("episodes", "failures", "error_sum"):
        setattr(pooled, key, local[0]["outcomes"][key] + local[1]["outcomes"][key])
    pooled.error_max = torch.maximum(local[0]["outcomes"]["error_max"],
                                     local[1]["outcomes"]["error_max"])
    sampling = AdaptiveSamplingConfig(source="episodes")
    seen, failed, e_mean, e_max = pooled.summary(sampling.fail_rate)
    if seen.any():
        expected = update_probabilities(local[0]["probs"], failed, e_mean, e_max, seen,
                                        sampling)
        torch.testing.assert_close(ranks[0]["probs"], expected)
    table = ErrorTable({k: tuple(v.shape) for k, v in local[0]["error_sums"].items()})
    table.sums = {k: local[0]["error_sums"][k] + local[1]["error_sums"][k]
                  for k in table.sums}
    table.counts = local[0]["error_counts"] + local[1]["error_counts"]
    sigma = {k: v.clone() for k, v in local[0]["sigma"].items()}
    defaults = {t.name: float(t.sigma) for t in task_preset("ams").rewards
                if t.sigma is not None}
    update_sigma(sigma, defaults, table, RewardShapingConfig())
    for name, value in sigma.items():
        torch.testing.assert_close(ranks[0]["sigma"][name], value)
    # Only rank 0 wrote the run folder: one row per iteration.
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").open()]
    assert [r["iteration"] for r in rows] == [1, 2]
