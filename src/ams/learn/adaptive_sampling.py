"""Adaptive sampling, the paper's Sec. III-D, as written.

Every K iterations each evaluated motion i is judged by execution failure and its mean and
max tracking errors. Among successful motions τ_poor = P75 and τ_good = P25 of each error;
p_i ← p_i·γ_fail for failures, else p_i·g_i with
g_i = 1 + w_mean (f_mean(e_mean) − 1) + w_max (f_max(e_max) − 1) and

    f(e) = β_min + (β_max − β_min)·r_poor        if e > τ_poor
           α_min + (α_max − α_min)·(1 − r_good)  if e < τ_good
           1                                     otherwise,

with r_poor = (e − τ_poor)/(e_max − τ_poor) and r_good = (τ_good − e)/(τ_good − e_min),

e_max, e_min the extremes among the successful motions of this evaluation. Then normalise,
clamp to p_min = λ/N and renormalise. Motions not seen since the last update keep p_i.

Two departures, each a setting and on by default (docs/experiments.md "Milestone 2": why a synthetic
clip is lost late; paired 60-minute runs on two seeds, M60as/M60bf2 and M60as1/M60bf2s1,
mean frame-0 success over iterations 1,000-2,500 44.4 % against 35.8 %):
``rank_within_source`` takes the percentiles among the successful motions of the same data
source, since a MoCap clip tracked end to end has 2-5× a synthetic clip's error and was
otherwise always "poor" (it grew like a failure while every tracked synthetic clip decayed
to p_min in two evaluations); ``refail_share`` lifts a motion that fails after it
succeeded at the previous judgement to at least that share of 1/N before the update, where
×γ_fail alone kept it near p_min beside the motions that failed all along.

"Failed motions during evaluation": by default (``source="evaluation"``) the outcomes are
the loop's frame-0 evaluation of every training clip (ams.evaluate.curve: the paper's
0.5 m rule, the errors up to the failure frame), so the update runs once per evaluation.
``source="episodes"`` judges motions by the training episodes that ended since the last
update instead. Those start at random (failure-aware) frames and end on the training
terminations, and in a 60-minute run they starved the clips that mattered: the six
synthetic clips were "successful" from random starts, fell to p_min = 2.2 % each (λ = 0.2), and
never got past their one-leg holds from frame 0, while two MoCap clips took 85 %.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ams.task.config import check_choice


@dataclass
class AdaptiveSamplingConfig:
    interval: int = 10  # iterations between updates (K)
    gamma_fail: float = 1.5
    beta_min: float = 1.05
    beta_max: float = 1.5
    alpha_min: float = 0.7
    alpha_max: float = 0.95
    w_mean: float = 0.5
    w_max: float = 0.5
    # λ: p_min = λ / N; the paper does not state it. At 0.2 a clip just tracked fell to
    # p_min within ~200 iterations and was lost again (9 clips: 0 % success from iteration
    # 2,200 on, the three failing MoCap clips holding 68 % of the samples); 0.5 keeps it at
    # ≥ 5.6 % (paired runs, docs/experiments.md "Milestone 2": success 24 % vs 9 % over
    # iterations 1,500-2,400, and 55.6 % at the 60 minutes' best).
    min_prob_factor: float = 0.5
    fail_rate: float = 0.5  # a motion failed when more than this share of its episodes did
    rank_within_source: bool = True  # percentiles per data source (module docstring)
    refail_share: float | None = 1.0  # a relapsed motion restarts from ≥ this × 1/N
    source: str = "evaluation"  # or "episodes"; see the module's docstring
    # Where p starts: "uniform", 1/N per clip as in the paper, or "frames", in proportion
    # to each clip's length, so that every second of motion gets the same share of
    # episodes (a 20 s clip beside 7 s ones otherwise gets ~3x fewer starts per frame),
    # or "sqrt_frames", in proportion to its square root, halfway between the two on a log
    # scale (the 20 s clip ~1.7x a 7 s one instead of 3x or 1x; docs/experiments.md).
    # While every clip fails, the update's γ_fail keeps this prior; p_min still applies.
    initial: str = "uniform"

    def __post_init__(self) -> None:
        check_choice("adaptive_sampling.source", self.source, SOURCES)
        check_choice("adaptive_sampling.initial", self.initial, INITIALS)


SOURCES = ("evaluation", "episodes")
INITIALS = ("uniform", "frames", "sqrt_frames")


def initial_probabilities(lengths: torch.Tensor, cfg: AdaptiveSamplingConfig) -> torch.Tensor:
    """p before the first judgement (M,): the chosen prior with every clip at p_min or
    above, the point the update's clamp-and-renormalise leaves unchanged (so all-failed
    judgements keep it exactly): floored clips at p_min, the rest in proportion."""
    weights = {"uniform": torch.ones(len(lengths), dtype=torch.float64),
               "frames": lengths.double().clamp(min=1),
               "sqrt_frames": lengths.double().clamp(min=1).sqrt()}[cfg.initial]
    p_min = min(cfg.min_prob_factor / len(lengths), 1.0 / len(lengths))
    floored = torch.zeros(len(lengths), dtype=torch.bool)
    while True:
        free = weights * ~floored
        p = torch.where(floored, torch.full_like(weights, p_min),
                        free / free.sum() * (1.0 - p_min * int(floored.sum())))
        below = ~floored & (p < p_min)
        if not below.any():
            return p.float()
        floored |= below


def adjustment(e: torch.Tensor, tau_poor: float, tau_good: float, e_max: float, e_min: float,
               cfg: AdaptiveSamplingConfig) -> torch.Tensor:
    """f(e) of the paper for a vector of errors."""
    def ratio(num: torch.Tensor, den: float) -> torch.Tensor:
        return (num / den).clamp(0.0, 1.0) if den > 0 else torch.zeros_like(num)

    poor = cfg.beta_min + (cfg.beta_max - cfg.beta_min) * ratio(e - tau_poor, e_max - tau_poor)
    good = cfg.alpha_min + (cfg.alpha_max - cfg.alpha_min) * (
        1.0 - ratio(tau_good - e, tau_good - e_min))
    return torch.where(e > tau_poor, poor, torch.where(e < tau_good, good, torch.ones_like(e)))


def update_probabilities(p: torch.Tensor, failed: torch.Tensor, e_mean: torch.Tensor,
                         e_max: torch.Tensor, seen: torch.Tensor,
                         cfg: AdaptiveSamplingConfig, source: torch.Tensor | None = None,
                         failed_before: torch.Tensor | None = None) -> torch.Tensor:
    """New sampling probabilities (M,) from one evaluation; all inputs are (M,).
    ``source``: a data-source id per motion (for ``rank_within_source``);
    ``failed_before``: the previous judgement's outcome (for ``refail_share``)."""
    p = p.double().clone()
    factor = torch.ones_like(p)
    success = seen & ~failed
    groups = torch.zeros_like(failed, dtype=torch.long) if source is None or not \
        cfg.rank_within_source else source.long()
    for group in groups.unique():
        ranked = success & (groups == group)
        if not ranked.any():
            continue
        for errors, weight in ((e_mean.double(), cfg.w_mean), (e_max.double(), cfg.w_max)):
            ok = errors[ranked]
            tau_poor = float(torch.quantile(ok, 0.75))
            tau_good = float(torch.quantile(ok, 0.25))
            f = adjustment(errors, tau_poor, tau_good, float(ok.max()), float(ok.min()), cfg)
            factor = torch.where(ranked, factor + weight * (f - 1.0), factor)
    factor = torch.where(seen & failed, torch.full_like(p, cfg.gamma_fail),
                         torch.where(success, factor, torch.ones_like(p)))
    if cfg.refail_share is not None and failed_before is not None:
        relapsed = seen & failed & ~failed_before
        p = torch.where(relapsed, p.clamp(min=cfg.refail_share / len(p)), p)
    p = p * factor
    p = p / p.sum()
    p = p.clamp(min=cfg.min_prob_factor / len(p))
    return (p / p.sum()).float()


class MotionOutcomes:
    """Per-motion episode outcomes gathered between two updates."""

    def __init__(self, num_motions: int):
        self.episodes = torch.zeros(num_motions)
        self.failures = torch.zeros(num_motions)
        self.error_sum = torch.zeros(num_motions)
        self.error_max = torch.zeros(num_motions)

    def add(self, motion: int, failed: bool, mean_error: float, max_error: float) -> None:
        self.episodes[motion] += 1
        self.failures[motion] += float(failed)
        self.error_sum[motion] += mean_error
        self.error_max[motion] = max(float(self.error_max[motion]), max_error)

    def summary(self, fail_rate: float) -> tuple[torch.Tensor, ...]:
        """(seen, failed, mean error, max error) per motion."""
        seen = self.episodes > 0
        failed = seen & (self.failures > fail_rate * self.episodes)
        e_mean = self.error_sum / self.episodes.clamp(min=1)
        return seen, failed, e_mean, self.error_max.clone()

    def state_dict(self) -> dict:
        return {k: v.clone() for k, v in vars(self).items()}

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value.clone())
