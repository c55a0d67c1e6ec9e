"""Foot contact labels from kinematics, for sources that carry none.

A foot is in contact when its sole site is on the floor and barely moving horizontally,
the usual rule in retargeting pipelines (height and speed thresholds, floor at z = 0). "On
the floor" is the clip checks' rule (ams.robot.floor), so a label never contradicts it.
"""

from __future__ import annotations

import numpy as np

from ams.robot.floor import FLOOR_TOLERANCE_M

CONTACT_HEIGHT_M = FLOOR_TOLERANCE_M
CONTACT_SPEED_M_S = 0.3


def foot_contacts(foot_pos: np.ndarray, fps: float, height: float = CONTACT_HEIGHT_M,
                  speed: float = CONTACT_SPEED_M_S) -> np.ndarray:
    """(T, 2) bool [left, right] from sole positions (T, 2, 3) in the world frame."""
    if foot_pos.shape[0] < 2:
        return foot_pos[..., 2] < height
    velocity = np.gradient(foot_pos, 1.0 / fps, axis=0)
    planar_speed = np.linalg.norm(velocity[..., :2], axis=-1)
    return (foot_pos[..., 2] < height) & (planar_speed < speed)
