"""Foot contact labels from kinematics, for sources that carry none.

A foot is in contact when its sole site is near the floor and barely moving horizontally,
the usual rule in retargeting pipelines (height and speed thresholds, floor at z = 0).
"""

from __future__ import annotations

import numpy as np

CONTACT_HEIGHT_M = 0.04
CONTACT_SPEED_M_S = 0.3


def foot_contacts(foot_pos: np.ndarray, fps: float, height: float = CONTACT_HEIGHT_M,
                  speed: float = CONTACT_SPEED_M_S) -> np.ndarray:
    """(T, 2) bool [left, right] from sole positions (T, 2, 3) in the world frame."""
    if foot_pos.shape[0] < 2:
        return foot_pos[..., 2] < height
    velocity = np.gradient(foot_pos, 1.0 / fps, axis=0)
    planar_speed = np.linalg.norm(velocity[..., :2], axis=-1)
    return (foot_pos[..., 2] < height) & (planar_speed < speed)
