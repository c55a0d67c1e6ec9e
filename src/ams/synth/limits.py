"""The joint ranges generated motions keep to: the task's soft limits, ankles tighter."""

from __future__ import annotations

import numpy as np

from ams.robot import Robot
from ams.robot.g1 import reference_limits
from ams.synth.config import SynthConfig


def generator_limits(robot: Robot, cfg: SynthConfig) -> np.ndarray:
    """(J, 2) the range of each joint that Algorithm 1 may use: the reference ranges of
    ams.robot.g1.reference_limits, with the ankle pitches at ``cfg.ankle_pitch_share``."""
    return reference_limits(robot.joint_names, robot.joint_limits, cfg.ankle_pitch_share)
