"""The task on a GPU without a GPU: its per-step maths checked on another device.

torch's ``meta`` device holds shapes and no data, and its ops refuse a host tensor beside
theirs as CUDA's do (a 0-d scalar and a host index excepted, on both), so it catches the
bug a first CUDA run would hit: a tensor made on the host inside the step. (Fake CUDA
tensors cannot index on a CPU-only torch build.) Here the env's whole step state (spec,
motion bank, buffers, episode, adaptive state) goes to that device and every kernel of a
step runs on it. The values are the CPU tests' business.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ams.errors import AmsError
from ams.robot import Robot
from ams.task import kernels
from ams.task.config import Runtime, TaskConfig
from ams.task.device import to_device
from ams.task.env import TrackingEnv
from tests.conftest import lopsided_clip, standing_clip

DEVICE = torch.device("meta")  # the stand-in for cuda (module docstring)


def tensors(value) -> list[torch.Tensor]:
    """Every tensor inside a kernel's result (dataclasses, dicts, tuples)."""
    if isinstance(value, torch.Tensor):
        return [value]
    if isinstance(value, dict):
        return [t for v in value.values() for t in tensors(v)]
    if isinstance(value, (list, tuple)):
        return [t for v in value for t in tensors(v)]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [t for f in dataclasses.fields(value) for t in tensors(getattr(value, f.name))]
    return []


@pytest.mark.parametrize("randomized", [False, True])
def test_every_kernel_of_a_step_runs_on_the_env_device(g1_23: Robot, randomized: bool) -> None:
    cfg = TaskConfig()
    if randomized:  # the action delay queue and the teacher's randomisation summary
        cfg = dataclasses.replace(cfg, randomization=dataclasses.replace(
            cfg.randomization, enabled=True))
    clips = [standing_clip(g1_23, frames=30), lopsided_clip(g1_23)]
    env = TrackingEnv(cfg, g1_23, clips, 4, seed=0)
    n, j = env.num_envs, env.num_actions
    env.bank.to(DEVICE)
    spec = to_device(env.spec, DEVICE)
    raw = to_device(env.backend.raw, DEVICE)
    episode = to_device(env.episode, DEVICE)
    adaptive = to_device(env.adaptive, DEVICE)
    delay, offset = env.randomizer.delay.to(DEVICE), env.randomizer.joint_offset.to(DEVICE)
    observed = env.randomizer.observed().to(DEVICE)
    actions = torch.zeros(n, j, device=DEVICE)
    proposal = torch.zeros(n, dtype=torch.long, device=DEVICE)
    draws = torch.rand(n, 4 + j, device=DEVICE)
    fresh = torch.zeros(n, dtype=torch.bool, device=DEVICE)
    uniform = torch.rand(n, 2 + j, device=DEVICE)

    commanded = kernels.joint_targets(spec, actions, episode, delay, offset)
    out = kernels.evaluate(spec, raw, commanded.episode, adaptive, proposal, draws, True)
    observed_out = kernels.observe(spec, raw, out.restart.episode, fresh, observed)
    restarted = kernels.restart(spec, fresh, episode.motion, episode.frame, uniform,
                                episode, fresh)
    results = [commanded, out, observed_out, restarted,
               kernels.context(spec, raw, episode)]
    found = [t for result in results for t in tensors(result)]
    assert found and {t.device for t in found} == {DEVICE}
    assert observed_out.observations["teacher"].shape == (n, env.teacher_obs_size)


def test_to_device_moves_tensors_and_keeps_what_holds_none(g1_23: Robot) -> None:
    env = TrackingEnv(TaskConfig(), g1_23, [standing_clip(g1_23)], 2, seed=0)
    moved = to_device(env.spec, DEVICE)
    assert moved is not env.spec and moved.cfg is env.spec.cfg  # configs are not copied
    assert moved.body_index.is_meta and env.spec.body_index.device.type == "cpu"
    assert all(v.is_meta for v in moved.groups.values())
    assert to_device(env.spec, torch.device("cpu")) is env.spec  # nothing to move


def test_a_cuda_device_needs_the_warp_backend() -> None:
    with pytest.raises(AmsError, match="needs runtime.backend 'warp'"):
        Runtime(device="cuda")
    with pytest.raises(AmsError, match="expected cpu, cuda or cuda:K"):
        Runtime(backend="warp", device="gpu0")
    assert Runtime(backend="warp", device="cuda:1").device == "cuda:1"


def test_each_rank_of_a_multi_gpu_run_takes_the_gpu_of_its_local_rank() -> None:
    from ams.learn.distributed import Ranks, process_group_backend, rank_runtime

    runtime = Runtime(backend="warp", device="cuda")
    second = Ranks(rank=3, local_rank=1, world_size=4)
    assert rank_runtime(runtime, second).device == "cuda:1"
    assert rank_runtime(runtime, Ranks()).device == "cuda"  # one process: torch's current
    pinned = Runtime(backend="warp", device="cuda:0")
    assert rank_runtime(pinned, second) is pinned  # a device named outright is kept
    # Gradients on the GPU need NCCL; the statistics AMS pools stay on the host (gloo).
    assert process_group_backend("cuda:1") == "cpu:gloo,cuda:nccl"
    assert process_group_backend("cpu") == "gloo"


def test_ams_train_refuses_a_gpu_for_the_c_engine_in_one_line(tmp_path) -> None:
    from tests.conftest import run_ams

    result = run_ams("train", "--motions", str(tmp_path / "lib"), "--out",
                     str(tmp_path / "run"), "--device", "cuda")
    assert result.returncode == 2
    assert "needs runtime.backend 'warp'" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "run").exists()
