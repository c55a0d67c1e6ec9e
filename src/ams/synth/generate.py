"""One clip end to end (sample → references → two-stage LM → pin → validate → clip), and
the library writer: ordered, resumable, optionally over worker processes.

Clip ``i`` depends only on (seed, i); results are consumed in index order, so the set of
accepted clips is the first N accepted indices whatever the worker count or resumes.
"""

from __future__ import annotations

import collections.abc
import contextlib
import multiprocessing
import os
import re
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ams.errors import AmsError
from ams.motion.clip import Clip, clip_from_joints
from ams.motion.library import Library
from ams.robot import load_robot
from ams.robot.g1 import DEFAULT_ROBOT
from ams.synth.config import SynthConfig
from ams.synth.optimise import optimise
from ams.synth.problem import Problem, pin_support
from ams.synth.references import References, build_references
from ams.synth.sampling import Sample, clip_rng, sample_clip
from ams.synth.solver import BandedLM
from ams.synth.validate import layout, segment_contacts, validate_segment


@dataclass
class Outcome:
    """What became of sample ``index``."""

    index: int
    clip: Clip | None
    reason: str | None
    numbers: dict
    solve_s: float
    validate_s: float
    sample: Sample | None = None
    refs: References | None = None


def clip_name(robot: str, seed: int, index: int) -> str:
    return f"synth_{robot}_s{seed}_{index:06d}"


class Generator:
    """Buffers and solver for one robot, built once and reused for every clip."""

    def __init__(self, robot: str, cfg: SynthConfig | None = None, dense: bool = False):
        self.cfg = cfg or SynthConfig()
        self.robot = load_robot(robot)
        self.problem = Problem(self.robot, self.cfg)
        self.lm = BandedLM(self.problem, dense=dense)

    def solve(self, sample: Sample) -> tuple[np.ndarray, References, float]:
        """The pinned, limit-clipped segment, its references and the raw limit violation."""
        refs = build_references(self.robot, self.cfg, sample)
        q, _, _ = optimise(self.problem, self.lm, sample, refs)
        adr = self.robot.qpos_adr
        low, high = self.problem.low, self.problem.high
        violation = float(np.maximum(low - q[:, adr], q[:, adr] - high).max(initial=0.0))
        q[:, adr] = np.clip(q[:, adr], low, high)
        return pin_support(self.problem, q), refs, max(violation, 0.0)

    def generate(self, seed: int, index: int, sample: Sample | None = None) -> Outcome:
        """Sample ``index`` of ``seed`` (or a given sample) through Algorithm 1."""
        start = time.perf_counter()
        sample = sample or sample_clip(self.robot, self.cfg, clip_rng(seed, index))
        try:
            q, refs, violation = self.solve(sample)
        except (np.linalg.LinAlgError, ValueError):
            return Outcome(index, None, "solver failed", {}, time.perf_counter() - start, 0.0,
                           sample)
        solved = time.perf_counter()
        reason, numbers = validate_segment(self.robot, self.cfg, sample, refs, q, violation)
        clip = None
        if reason is None:
            clip = self.to_clip(clip_name(self.robot.name, seed, index), sample, refs, q)
        return Outcome(index, clip, reason, numbers, solved - start,
                       time.perf_counter() - solved, sample, refs)

    def to_clip(self, name: str, sample: Sample, refs: References, q: np.ndarray) -> Clip:
        """Layout init → target → hold → reversed, with contact labels from the phases."""
        full = layout(self.cfg, q)
        labels = layout(self.cfg, segment_contacts(refs, sample.support))
        return clip_from_joints(self.robot, name=name, fps=self.cfg.fps, root_pos=full[:, 0:3],
                                root_quat=full[:, 3:7], joint_pos=full[:, self.robot.qpos_adr],
                                source="synthetic", support_foot=sample.support,
                                contacts=labels)


# -- worker processes --------------------------------------------------------------------------
_WORKER: Generator | None = None


def _init_worker(robot: str, cfg: SynthConfig) -> None:
    global _WORKER
    _WORKER = Generator(robot, cfg)


def _work(task: tuple[int, int]) -> Outcome:
    assert _WORKER is not None
    outcome = _WORKER.generate(*task)
    outcome.refs = None  # keep what crosses the process boundary small
    return outcome


@dataclass
class RunSummary:
    """Counts and timings of one `ams synth` run."""

    existing: int = 0
    accepted: int = 0
    tried: int = 0
    rejected: Counter = field(default_factory=Counter)
    solve_s: float = 0.0
    validate_s: float = 0.0
    wall_s: float = 0.0
    startup_s: float = 0.0
    written: list[str] = field(default_factory=list)

    @property
    def acceptance(self) -> float:
        return self.accepted / self.tried if self.tried else 0.0

    @property
    def clips_per_s(self) -> float:
        return self.accepted / self.wall_s if self.wall_s > 0 else 0.0

    def as_dict(self) -> dict:
        return {"existing": self.existing, "accepted": self.accepted, "tried": self.tried,
                "acceptance": round(self.acceptance, 4), "rejected": dict(self.rejected),
                "clips_per_s": round(self.clips_per_s, 3), "wall_s": round(self.wall_s, 3),
                "solve_s": round(self.solve_s, 3), "validate_s": round(self.validate_s, 3)}


def existing_indices(library: Library, robot: str, seed: int) -> list[int]:
    """Sample indices of this (robot, seed) already in the manifest."""
    pattern = re.compile(rf"^{re.escape(clip_name(robot, seed, 0)[:-6])}(\d+)$")
    return sorted(int(m.group(1)) for name in library.entries
                  if (m := pattern.match(name)) and library.entries[name].source == "synthetic")


@contextlib.contextmanager
def _one_blas_thread_each() -> Iterator[None]:
    """Spawned workers start with one BLAS/OpenMP thread each: W workers each running
    OpenBLAS on every core thrash (measured on 2 cores: 0.20 accepted clips/s against 1.5)."""
    names = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {name: os.environ.get(name) for name in names}
    os.environ.update({name: "1" for name in names})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _outcomes(robot: str, cfg: SynthConfig, seed: int, start: int, workers: int
              ) -> collections.abc.Generator[Outcome, None, None]:
    """Outcomes of indices start, start+1, … in order (endless; the caller stops). One
    worker too solves in a spawned process with one BLAS thread: the thread count changes
    OpenBLAS's summation order on some CPUs (an AMD EPYC guest here), and the clips of a
    seed must not depend on ``workers``."""
    context = multiprocessing.get_context("spawn")
    batch = 16 * workers
    with _one_blas_thread_each(), context.Pool(workers, initializer=_init_worker,
                                               initargs=(robot, cfg)) as pool:
        index = start
        while True:
            tasks = [(seed, i) for i in range(index, index + batch)]
            yield from pool.imap(_work, tasks, chunksize=1)
            index += batch


def run_synth(out: Path, count: int, robot: str = DEFAULT_ROBOT, seed: int = 0, workers: int = 1,
              cfg: SynthConfig | None = None,
              on_outcome: Callable[[Outcome, RunSummary], None] | None = None,
              save_every: int = 1, split: str = "train") -> RunSummary:
    """Fill library ``out`` up to ``count`` accepted clips of (robot, seed)."""
    if count < 0:
        raise AmsError(f"--count must be ≥ 0, got {count}")
    if workers < 1:
        raise AmsError(f"--workers must be ≥ 1, got {workers}")
    cfg = cfg or SynthConfig()
    load_robot(robot)  # a one-line error for an unknown robot before any worker starts
    library = Library(out)
    done = existing_indices(library, robot, seed)
    summary = RunSummary(existing=len(done))
    if len(done) >= count:
        return summary
    start = time.perf_counter()
    outcomes = _outcomes(robot, cfg, seed, done[-1] + 1 if done else 0, workers)
    try:
        for outcome in outcomes:
            summary.tried += 1
            summary.solve_s += outcome.solve_s
            summary.validate_s += outcome.validate_s
            if outcome.clip is None:
                summary.rejected[outcome.reason or "unknown"] += 1
            else:
                library.add(outcome.clip, split)
                summary.accepted += 1
                summary.written.append(outcome.clip.name)
                if summary.accepted % save_every == 0:
                    library.save()
            if on_outcome:
                on_outcome(outcome, summary)
            if summary.existing + summary.accepted >= count:
                break
    finally:
        outcomes.close()  # stops the pool
        library.save()
        summary.wall_s = time.perf_counter() - start
    return summary
