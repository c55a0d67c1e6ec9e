"""Incremental retargeting of a landmark stream (MediaPipe Pose, 33 world landmarks).

For teleoperation a frame arrives, a G1 pose must leave. ``StreamRetargeter.step`` keeps a
short window of past frames (for contacts and the floor), freezes the human's segment
lengths after a few frames of calibration, and warm-starts the IK from the previous frame.
MediaPipe world landmarks are hip-centred, so the G1 stays over the origin horizontally and
its lower foot is always on the floor (such a stream cannot show a jump).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ams.retarget.ik import FrameIK, FrameTargets
from ams.retarget.skeletons import KEYPOINTS
from ams.retarget.targets import build_targets, segment_lengths
from ams.robot import Robot

# MediaPipe Pose landmark index for each keypoint (the head is the ears' midpoint).
MEDIAPIPE_33: dict[str, tuple[int, ...]] = {
    "pelvis": (23, 24), "left_hip": (23,), "left_knee": (25,), "left_ankle": (27,),
    "left_toe": (31,), "right_hip": (24,), "right_knee": (26,), "right_ankle": (28,),
    "right_toe": (32,), "chest": (11, 12), "head": (7, 8),
    "left_shoulder": (11,), "left_elbow": (13,), "left_wrist": (15,),
    "right_shoulder": (12,), "right_elbow": (14,), "right_wrist": (16,),
}
# MediaPipe world axes (x right, y down, z away from the camera) → ours (x toward the
# camera, y to the camera's right, z up), a proper rotation: (x, y, z) → (−z, x, −y).
MEDIAPIPE_TO_Z_UP = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def mediapipe_keypoints(landmarks: np.ndarray) -> np.ndarray:
    """(..., 33, 3) MediaPipe world landmarks → (..., K, 3) keypoints, Z-up, metres."""
    landmarks = np.asarray(landmarks, dtype=np.float64) @ MEDIAPIPE_TO_Z_UP.T
    return np.stack([landmarks[..., list(MEDIAPIPE_33[k]), :].mean(axis=-2)
                     for k in KEYPOINTS], axis=-2)


class StreamRetargeter:
    """One G1 pose per incoming landmark frame, warm-started from the last one."""

    def __init__(self, robot: Robot, fps: float = 30.0, window_s: float = 1.0,
                 calibration_frames: int = 15) -> None:
        self.fps = fps
        self.ik = FrameIK(robot)
        self.window: deque[np.ndarray] = deque(maxlen=max(2, int(round(window_s * fps))))
        self.calibration: list[np.ndarray] = []
        self.calibration_frames = calibration_frames
        self.lengths: np.ndarray | None = None

    def step_keypoints(self, keypoints: np.ndarray) -> np.ndarray:
        """qpos (nq,) for one frame of keypoints (K, 3) in metres, Z-up."""
        if self.lengths is None:
            self.calibration.append(keypoints)
            if len(self.calibration) >= self.calibration_frames:
                self.lengths = segment_lengths(np.stack(self.calibration))
        self.window.append(keypoints)
        window = np.stack(self.window if len(self.window) > 1 else [keypoints] * 2)
        lengths = self.lengths if self.lengths is not None else segment_lengths(window)
        targets = build_targets(window, self.ik.skeleton, self.fps, lengths, hip_centred=True)
        return self.ik.solve(FrameTargets.at(targets, targets.frames - 1), 1.0 / self.fps)

    def step(self, landmarks: np.ndarray) -> np.ndarray:
        """qpos (nq,) for one frame of MediaPipe world landmarks (33, 3)."""
        return self.step_keypoints(mediapipe_keypoints(landmarks))
