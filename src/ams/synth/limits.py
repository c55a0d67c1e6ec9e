"""The joint ranges generated motions keep to: the task's soft limits, ankles tighter."""

from __future__ import annotations

import numpy as np

from ams.robot import Robot
from ams.robot.g1 import soft_limits
from ams.synth.config import SynthConfig


def generator_limits(robot: Robot, cfg: SynthConfig) -> np.ndarray:
    """(J, 2) the range of each joint that Algorithm 1 may use: inside the tracking task's
    joint-limit penalty (ams.robot.g1.soft_limits), the ankle pitches at
    ``cfg.ankle_pitch_share`` of theirs so that a loaded stance ankle has room to lag."""
    limits = robot.soft_joint_limits.copy()
    ankle = np.array(["ankle_pitch" in name for name in robot.joint_names])
    limits[ankle] = soft_limits(robot.joint_limits[ankle], cfg.ankle_pitch_share)
    return limits
