"""Adaptive sampling and adaptive reward shaping on hand-built error tables."""

import dataclasses

import pytest
import torch

from ams.learn.adaptive_sampling import (
    AdaptiveSamplingConfig,
    MotionOutcomes,
    adjustment,
    initial_probabilities,
    update_probabilities,
)
from ams.learn.reward_shaping import ErrorTable, RewardShapingConfig, update_sigma

# The paper's rule as written: both departures off.
CFG = AdaptiveSamplingConfig(gamma_fail=2.0, beta_min=1.2, beta_max=2.0, alpha_min=0.5,
                             alpha_max=0.9, w_mean=0.5, w_max=0.5, min_prob_factor=0.1,
                             rank_within_source=False, refail_share=None)


def _update(p, failed, e_mean, e_max, seen=None, cfg=CFG):
    n = len(p)
    seen = torch.ones(n, dtype=torch.bool) if seen is None else torch.tensor(seen)
    return update_probabilities(torch.tensor(p), torch.tensor(failed), torch.tensor(e_mean),
                                torch.tensor(e_max), seen, cfg)


def test_adjustment_follows_the_paper_piecewise_rule():
    e = torch.tensor([0.0, 0.1, 0.25, 0.4, 0.5])  # min, below τ_good, middle, above τ_poor, max
    f = adjustment(e, tau_poor=0.3, tau_good=0.2, e_max=0.5, e_min=0.0, cfg=CFG)
    # e = e_min: r_good = 1 → α_min; e = 0.1: r_good = 0.5 → α_min + (α_max − α_min)·0.5
    assert f[0] == pytest.approx(0.5) and f[1] == pytest.approx(0.7)
    assert f[2] == 1.0
    # e = 0.4: r_poor = 0.5 → β_min + (β_max − β_min)·0.5; e = e_max → β_max
    assert f[3] == pytest.approx(1.6) and f[4] == pytest.approx(2.0)


def test_update_on_a_hand_built_table():
    # Five successful motions with errors 1..5 (mean and max alike) and one failure.
    errors = [1.0, 2.0, 3.0, 4.0, 5.0, 9.0]
    failed = [False] * 5 + [True]
    p = _update([1 / 6] * 6, failed, errors, errors)
    # τ_good = P25 = 2, τ_poor = P75 = 4 over the successful 1..5.
    g = torch.tensor([0.5, 1.0, 1.0, 1.0, 2.0, 2.0])  # motion 0: α_min, 4: β_max, 5: γ_fail
    expected = g / g.sum()
    expected = expected.clamp(min=0.1 / 6)
    expected = expected / expected.sum()
    torch.testing.assert_close(p, expected.float())
    assert p.sum() == pytest.approx(1.0)


def test_ties_leave_probabilities_unchanged():
    p = _update([0.25] * 4, [False] * 4, [0.3] * 4, [0.6] * 4)
    torch.testing.assert_close(p, torch.full((4,), 0.25))


def test_all_failed_keeps_the_distribution():
    p = _update([0.1, 0.2, 0.7], [True] * 3, [1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    torch.testing.assert_close(p, torch.tensor([0.1, 0.2, 0.7]))


def test_the_frames_prior_shares_episodes_by_clip_length_above_the_floor():
    lengths = torch.tensor([1000, 350, 350, 100])
    uniform = initial_probabilities(lengths, AdaptiveSamplingConfig(min_prob_factor=0.5))
    torch.testing.assert_close(uniform, torch.full((4,), 0.25))
    frames = AdaptiveSamplingConfig(initial="frames", min_prob_factor=0.5)
    p = initial_probabilities(lengths, frames)
    # 100/1800 is below p_min = 0.5/4: floored there, the rest shares 0.875 in proportion.
    torch.testing.assert_close(p, torch.tensor([1000, 350, 350, 0]) / 1700 * 0.875
                               + torch.tensor([0, 0, 0, 0.125]))
    assert float(p[0] / p[1]) == pytest.approx(1000 / 350, rel=1e-5) and p[1] == p[2]
    # While every clip fails, the update keeps the prior.
    kept = _update(p.tolist(), [True] * 4, [1.0] * 4, [1.0] * 4, cfg=frames)
    torch.testing.assert_close(kept, p)
    # The square-root prior: 1000 and 100 frames weigh sqrt(10):1, none below p_min here.
    root = initial_probabilities(lengths, AdaptiveSamplingConfig(initial="sqrt_frames",
                                                                 min_prob_factor=0.5))
    torch.testing.assert_close(root, lengths.double().sqrt().div(lengths.double().sqrt().sum())
                               .float())
    assert float(root[0] / root[3]) == pytest.approx(10 ** 0.5, rel=1e-5)
    with pytest.raises(Exception, match="adaptive_sampling.initial"):
        AdaptiveSamplingConfig(initial="lengths")


def test_single_motion_library_stays_at_one():
    for failed in (True, False):
        assert _update([1.0], [failed], [0.2], [0.4]).tolist() == [1.0]


def test_minimum_probability_floor_and_unseen_motions():
    cfg = AdaptiveSamplingConfig(gamma_fail=100.0, min_prob_factor=0.5)
    p = _update([0.5, 0.5, 0.0], [True, False, False], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0],
                seen=[True, True, False], cfg=cfg)
    # [0.5·100, 0.5, 0] normalised, clamped to p_min = 0.5/3, renormalised (paper order).
    raw = torch.tensor([50.0, 0.5, 0.0]) / 50.5
    clamped = raw.clamp(min=0.5 / 3)
    torch.testing.assert_close(p, clamped / clamped.sum())
    assert p[1] == p[2] > 0  # the unseen motion is floored, never dropped


def test_ranking_within_source_stops_a_tracked_mocap_clip_growing_like_a_failure():
    # Three synthetic successes (errors 1, 2, 3) and one MoCap success with 5× the error.
    errors = [1.0, 2.0, 3.0, 10.0]
    args = ([0.25] * 4, [False] * 4, errors, errors)
    pooled = _update(*args)
    assert pooled[3] > 0.25 and pooled[0] < 0.25  # the paper's rule: MoCap "poor"
    cfg = dataclasses.replace(CFG, rank_within_source=True)
    source = torch.tensor([1, 1, 1, 0])  # synthetic, synthetic, synthetic, MoCap
    ranked = update_probabilities(*(torch.tensor(a) for a in args),
                                  torch.ones(4, dtype=torch.bool), cfg, source=source)
    # Alone in its source the MoCap clip is neither poor nor good: factor 1; the synthetic
    # clips are ranked among themselves (motion 0 good, 2 poor).
    assert ranked[0] < ranked[1] < ranked[2]
    g = torch.tensor([0.5, 1.0, 2.0, 1.0])
    torch.testing.assert_close(ranked, (g / g.sum()).float())


def test_a_relapsed_motion_restarts_from_a_share_of_uniform():
    cfg = dataclasses.replace(CFG, refail_share=1.0, min_prob_factor=0.0)
    p = torch.tensor([0.02, 0.49, 0.49])
    failed = torch.tensor([True, True, False])
    errors = torch.tensor([1.0, 1.0, 1.0])
    seen = torch.ones(3, dtype=torch.bool)
    before = torch.tensor([False, True, False])  # motion 0 succeeded last time: a relapse
    new = update_probabilities(p, failed, errors, errors, seen, cfg, failed_before=before)
    raw = torch.tensor([1 / 3, 0.49, 0.49]) * torch.tensor([2.0, 2.0, 1.0])
    torch.testing.assert_close(new, (raw / raw.sum()).float())
    chronic = update_probabilities(p, failed, errors, errors, seen, cfg,
                                   failed_before=torch.ones(3, dtype=torch.bool))
    assert chronic[0] < 0.03  # a motion that failed all along keeps its share


def test_motion_outcomes_summarise_episodes():
    outcomes = MotionOutcomes(3)
    outcomes.add(0, failed=True, mean_error=0.3, max_error=0.6)
    outcomes.add(0, failed=False, mean_error=0.1, max_error=0.2)
    outcomes.add(0, failed=True, mean_error=0.2, max_error=0.9)
    outcomes.add(1, failed=False, mean_error=0.05, max_error=0.1)
    seen, failed, e_mean, e_max = outcomes.summary(fail_rate=0.5)
    assert seen.tolist() == [True, True, False] and failed.tolist() == [True, False, False]
    assert e_mean[0] == pytest.approx(0.2) and e_max[0] == pytest.approx(0.9)


def test_sigma_moves_by_ema_per_motion_within_bounds():
    sigma = {"body_pos": torch.full((3, 2), 0.09)}
    table = ErrorTable({"body_pos": (3, 2)})
    motion = torch.tensor([0, 0, 2])
    table.add(motion, {"body_pos": torch.tensor([[0.01, 0.03], [0.03, 0.05], [1.0, 1.0]])})
    cfg = RewardShapingConfig(alpha=0.5, min_scale=0.1, max_scale=1.0)
    update_sigma(sigma, {"body_pos": 0.09}, table, cfg)
    # motion 0: mean err (0.02, 0.04) → 0.5·0.09 + 0.5·err
    torch.testing.assert_close(sigma["body_pos"][0], torch.tensor([0.055, 0.065]))
    assert sigma["body_pos"][1].tolist() == pytest.approx([0.09, 0.09])  # unseen: unchanged
    assert sigma["body_pos"][2].tolist() == pytest.approx([0.09, 0.09])  # capped at the preset
    for _ in range(50):
        table.clear()
        table.add(torch.tensor([0]), {"body_pos": torch.zeros(1, 2)})
        update_sigma(sigma, {"body_pos": 0.09}, table, cfg)
    assert sigma["body_pos"][0].tolist() == pytest.approx([0.009, 0.009])  # floor 0.1 × 0.09


def test_every_table_row_is_a_preset_the_cli_offers_and_the_table_names():
    """Table I's rows have one registry; the CLI's help (kept free of torch imports for
    start-up speed) and the table's labels must name exactly its rows."""
    import typing

    from ams.cli import learn as cli_learn
    from ams.evaluate.table import ROW_NAMES
    from ams.learn.config import TRAIN_PRESETS, train_config

    hint = typing.get_type_hints(cli_learn.train, include_extras=True)["preset"]
    offered = str(hint.__metadata__[0].help)
    assert [n.strip() for n in offered.split(",")] == list(TRAIN_PRESETS)
    assert ROW_NAMES.keys() == TRAIN_PRESETS.keys()
    for name, row in TRAIN_PRESETS.items():
        cfg = train_config(name, compile=False)
        assert (cfg.adaptive_sampling is not None) == row.adaptive_sampling
        assert (cfg.reward_shaping is not None) == row.reward_shaping
        assert cfg.task.preset == row.task
