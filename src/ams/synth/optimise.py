"""Algorithm 1's two stages: tracking first, then tracking plus balance from that start."""

from __future__ import annotations

import numpy as np

from ams.synth.problem import Problem
from ams.synth.references import References
from ams.synth.sampling import Sample
from ams.synth.solver import BandedLM, SolveStats


def optimise(problem: Problem, lm: BandedLM, sample: Sample, refs: References
             ) -> tuple[np.ndarray, SolveStats, SolveStats]:
    """Stage 1 (pose tracking, limits, rest, smoothness) then stage 2 (+ CoM balance)."""
    cfg = problem.cfg
    q = np.tile(sample.qpos_init, (problem.frames, 1))
    problem.set_task(sample.support, refs, sample.qpos_init, stage=1)
    q, stage1 = lm.run(q, cfg.stage1_iters, cfg.tol)
    problem.set_task(sample.support, refs, sample.qpos_init, stage=2)
    q, stage2 = lm.run(q, cfg.stage2_iters, cfg.tol)
    return q, stage1, stage2
