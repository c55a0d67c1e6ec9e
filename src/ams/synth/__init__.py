"""Synthetic balance motions (the paper's Algorithm 1): sample → SE(3) references → two-stage
Levenberg–Marquardt trajectory optimisation → validation on the MuJoCo model → clips."""

from ams.synth.config import SynthConfig
from ams.synth.generate import Generator, Outcome, RunSummary, run_synth

__all__ = ["Generator", "Outcome", "RunSummary", "SynthConfig", "run_synth"]
