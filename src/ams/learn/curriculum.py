"""Termination curriculum: lenient tracking terminations first, the task's own at the end.

Early policies fall within a second on single-leg clips, so with the task's thresholds
most samples are of the first few frames of falling. Starting with wider thresholds (ASAP
does the same) lets episodes run long enough to meet the later frames of each clip; the
thresholds then shrink linearly to the task's, which evaluation always uses. The schedule
is by iteration, so a resumed run continues it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TerminationCurriculum:
    start_scale: float = 2.0  # thresholds × this at iteration 0
    iterations: int = 600  # ... and × 1 from this iteration on

    def scale(self, iteration: int) -> float:
        progress = min(1.0, max(iteration, 0) / max(self.iterations, 1))
        return self.start_scale + (1.0 - self.start_scale) * progress


@dataclass
class AssistCurriculum:
    """The pelvis assist (TaskConfig.assist) at full strength first, fading linearly to
    nothing: a policy meets the whole clip while it cannot fall yet, then takes over the
    balance. By iteration, so a resumed run continues it exactly."""

    iterations: int = 400  # assist × 1 at iteration 0, × 0 from here on

    def scale(self, iteration: int) -> float:
        return max(0.0, 1.0 - max(iteration, 0) / max(self.iterations, 1))
