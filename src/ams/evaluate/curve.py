"""The curve that matters, during training: the paper's success rule from frame 0.

Training episodes start at random frames and end on training terminations, so their
"success" says little about the metric users read (every clip from its first frame, to its
last, under the 0.5 m rule). Every few iterations the loop hands its deterministic policy
to this evaluator, which plays each training clip once from frame 0 exactly as `ams eval`
does and returns a few scalars for TensorBoard and metrics.jsonl, and each clip's outcome
for the paper's adaptive sampling ("failed motions during evaluation").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ams.evaluate.metrics import Rollout, aggregate, evaluate_rollout
from ams.evaluate.rollout import run_rollouts
from ams.motion.clip import Clip
from ams.task.config import TaskConfig

ActFn = Callable[[dict[str, torch.Tensor]], torch.Tensor]
# Each clip's frames tracked (%) is logged under this prefix + its name + this suffix.
PER_CLIP_PREFIX, PER_CLIP_SUFFIX = "EvalMotion/", "_tracked_pct"


@dataclass
class FrameZeroResult:
    """One evaluation: scalars to log and, per clip (in the evaluator's clip order), the
    outcome adaptive sampling reads."""

    logs: dict[str, float]
    names: list[str]
    failed: torch.Tensor  # (M,) bool: the 0.5 m rule fired before the clip's end
    mean_error_m: torch.Tensor  # (M,) mean body position error up to the failure frame
    max_error_m: torch.Tensor  # (M,) the worst frame's


class FrameZeroEvaluator:
    """Success, g-MPJPE and the share of frames tracked, each clip from its first frame."""

    def __init__(self, task: TaskConfig, clips: list[Clip]):
        # Eager maths (run_rollouts' default runtime): a compile per evaluation would cost
        # more than the rollouts. Each rollout stops soon after its clip fails: what this
        # evaluator reports is decided by then.
        self.task = task
        self.clips = clips

    def __call__(self, act: ActFn) -> FrameZeroResult:
        rollouts = run_rollouts(self.task, self.clips, ["train"] * len(self.clips),
                                lambda obs, n: act, stop_after_failure=True)
        results = [evaluate_rollout(r) for r in rollouts]
        total = aggregate(results)
        possible = sum(_clip_frames(r) for r in rollouts)
        logs = {"Eval/success_pct": total["success_pct"],
                "Eval/g_mpjpe_mm": total["g_mpjpe_mm"],
                "Eval/frames_tracked_pct": 100.0 * sum(r.frames for r in results) / possible}
        for rollout, result in zip(rollouts, results, strict=True):
            logs[f"{PER_CLIP_PREFIX}{result.name}{PER_CLIP_SUFFIX}"] = (
                100.0 * result.frames / max(_clip_frames(rollout), 1))
        return FrameZeroResult(
            logs=logs, names=[r.name for r in results],
            failed=torch.tensor([not r.success for r in results]),
            mean_error_m=torch.tensor([r.g_mpjpe_mm / 1000 for r in results]),
            max_error_m=torch.tensor([r.max_deviation_m for r in results]))


def _clip_frames(rollout: Rollout) -> int:
    return len(rollout.body_pos) if rollout.clip_frames is None else rollout.clip_frames
