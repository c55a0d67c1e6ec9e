"""`ams bench synth`: steady-state accepted clips/s, the time split, and the banded LM step
against a dense Cholesky step on the same normal equations (the baseline, same run)."""

from __future__ import annotations

import os
import time

import numpy as np
import scipy.linalg

from ams.robot.g1 import DEFAULT_ROBOT
from ams.synth.config import SynthConfig
from ams.synth.generate import Generator, _outcomes
from ams.synth.optimise import optimise
from ams.synth.references import build_references
from ams.synth.sampling import clip_rng, sample_clip
from ams.synth.solver import band_to_dense


def _step_times(generator: Generator, seed: int, repeats: int) -> tuple[float, float]:
    """Seconds per LM linear solve: banded vs dense, on one clip's stage-2 system."""
    sample = sample_clip(generator.robot, generator.cfg, clip_rng(seed, 0))
    refs = build_references(generator.robot, generator.cfg, sample)
    q, _, _ = optimise(generator.problem, generator.lm, sample, refs)
    _, r = generator.lm.cost(q)
    band, grad = generator.lm.normal_equations(q, r)
    band[0] += 1e-3 * (band[0] + 1e-3)
    start = time.perf_counter()
    for _ in range(repeats):
        banded = scipy.linalg.solveh_banded(band, grad, lower=True, check_finite=False)
    banded_s = (time.perf_counter() - start) / repeats
    dense_matrix = band_to_dense(band)
    start = time.perf_counter()
    for _ in range(max(1, repeats // 10)):
        dense = scipy.linalg.cho_solve(scipy.linalg.cho_factor(dense_matrix), grad)
    dense_s = (time.perf_counter() - start) / max(1, repeats // 10)
    if not np.allclose(banded, dense, rtol=1e-6, atol=1e-9):
        raise RuntimeError("banded and dense LM steps disagree")
    return banded_s, dense_s


def bench_synth(robot: str = DEFAULT_ROBOT, samples: int = 24, workers: int | None = None,
                seed: int = 0, cfg: SynthConfig | None = None) -> dict:
    """Time ``samples`` clips after a warm-up of one clip per worker."""
    cfg = cfg or SynthConfig()
    workers = workers or os.cpu_count() or 1
    start = time.perf_counter()
    generator = Generator(robot, cfg)
    compile_s = time.perf_counter() - start
    banded_s, dense_s = _step_times(generator, seed, repeats=20)

    outcomes = _outcomes(robot, cfg, seed, 1000, workers)
    warm = [next(outcomes) for _ in range(workers)]  # pool start-up and first clips
    del warm
    start = time.perf_counter()
    accepted, solve_s, validate_s = 0, 0.0, 0.0
    rejected: dict[str, int] = {}
    for _ in range(samples):
        outcome = next(outcomes)
        accepted += outcome.clip is not None
        solve_s += outcome.solve_s
        validate_s += outcome.validate_s
        if outcome.reason:
            rejected[outcome.reason] = rejected.get(outcome.reason, 0) + 1
    wall = time.perf_counter() - start
    outcomes.close()
    return {
        "robot": robot,
        "workers": workers,
        "samples": samples,
        "accepted": accepted,
        "acceptance": round(accepted / samples, 4),
        "rejected": rejected,
        "accepted_clips_per_s": round(accepted / wall, 3),
        "samples_per_s": round(samples / wall, 3),
        "wall_s": round(wall, 3),
        "compile_s": round(compile_s, 4),
        "solve_s": round(solve_s, 3),  # summed over workers
        "validate_s": round(validate_s, 3),
        "solve_s_per_sample": round(solve_s / samples, 4),
        "validate_s_per_sample": round(validate_s / samples, 4),
        "frames": cfg.frames,
        "unknowns": cfg.frames * generator.problem.nv,
        "baseline": "dense Cholesky LM step on the same normal equations",
        "banded_step_s": round(banded_s, 6),
        "dense_step_s": round(dense_s, 6),
        "speedup_vs_dense_step": round(dense_s / banded_s, 2),
    }
