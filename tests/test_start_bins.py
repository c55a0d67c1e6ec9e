"""Failure-aware start frames within a clip: the pure rule and the reference bank's draw."""

from __future__ import annotations

import torch

from ams.learn.start_bins import StartBins, StartBinsConfig
from ams.task.motions import MotionBank

from .conftest import standing_clip


def test_failures_pull_starts_to_just_before_where_episodes_fail() -> None:
    bins = StartBins(torch.tensor([251, 101]), fps=50.0, cfg=StartBinsConfig())
    assert bins.bin_frames == 25 and bins.num_bins.tolist() == [10, 4]
    uniform = bins.probabilities()
    torch.testing.assert_close(uniform[0], torch.full((10,), 0.1))
    assert uniform[1, 4:].sum() == 0 and uniform[1, :4].sum() == 1
    bins.record(torch.tensor([0, 0, 0]), torch.tensor([155, 160, 170]))  # bin 6
    bins.update()
    p = bins.probabilities()
    assert int(p[0].argmax()) == 6
    assert p[0, 5] > p[0, 4] > p[0, 3] > p[0, 7]  # the kernel looks back, not ahead
    assert float(p[0].min()) >= 0.3 / 10 - 1e-6  # the uniform share keeps every bin alive
    torch.testing.assert_close(p.sum(1), torch.ones(2))
    torch.testing.assert_close(p[1], uniform[1])  # the other clip never failed


def test_the_failure_memory_fades_and_resumes_exactly() -> None:
    bins = StartBins(torch.tensor([251]), fps=50.0, cfg=StartBinsConfig(ema=0.5))
    bins.record(torch.tensor([0]), torch.tensor([10]))
    bins.update()
    first = bins.failures[0, 0].item()
    bins.update()
    assert bins.failures[0, 0].item() == 0.5 * first
    bins.record(torch.tensor([0]), torch.tensor([240]))
    copy = StartBins(torch.tensor([251]), fps=50.0, cfg=StartBinsConfig(ema=0.5))
    copy.load_state_dict(bins.state_dict())
    bins.update()
    copy.update()
    torch.testing.assert_close(copy.probabilities(), bins.probabilities())


def test_the_bank_draws_start_frames_from_the_bins(g1_23) -> None:
    clips = [standing_clip(g1_23, frames=120, name="a"), standing_clip(g1_23, frames=60,
                                                                       name="b")]
    bank = MotionBank(clips, g1_23, ["pelvis"], fps=50.0)
    n = 4000
    gen = torch.Generator().manual_seed(0)
    motion = torch.randint(0, 2, (n,), generator=gen)
    u = torch.rand(2, n, generator=gen)
    one_bin = bank.start_frame(motion, u[0], u[1], torch.ones(2, 1), 120)
    for m, length in ((0, 120), (1, 60)):
        frames = one_bin[motion == m]
        assert frames.min() == 0 and frames.max() == length - 2  # never the last frame
        assert abs(frames.float().mean().item() - (length - 2) / 2) < 0.05 * length
    probs = torch.zeros(2, 5)
    probs[0, 3] = 1.0  # frames 75..99 of clip a
    probs[1, :3] = 1 / 3  # clip b has three 25-frame bins: 0..24, 25..49, 50..58
    frames = bank.start_frame(motion, u[0], u[1], probs, 25)
    a, b = frames[motion == 0], frames[motion == 1]
    assert a.min() >= 75 and a.max() <= 99
    assert b.min() == 0 and b.max() == 58
