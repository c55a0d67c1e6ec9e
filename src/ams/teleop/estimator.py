"""3D human pose from RGB frames: MediaPipe's PoseLandmarker (BlazePose full), metric world
landmarks centred on the hips, and one person followed from frame to frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ams.teleop.pose_model import pose_task_path

LOWER_BODY = (23, 24, 25, 26, 27, 28)  # hips, knees, ankles
# A landmark below this visibility counts as out of the frame (MediaPipe's own default
# presence threshold is 0.5).
VISIBLE = 0.5


@dataclass
class Person:
    world: np.ndarray  # (33, 3) metres, hip-centred, MediaPipe axes (x right, y down)
    image: np.ndarray  # (33, 2) normalised image coordinates
    visibility: np.ndarray  # (33,)

    @property
    def centre(self) -> np.ndarray:
        return self.image[[23, 24]].mean(axis=0)

    @property
    def size(self) -> float:
        span = self.image.max(axis=0) - self.image.min(axis=0)
        return float(span[0] * span[1])

    @property
    def legs_visible(self) -> bool:
        return bool(np.all(self.visibility[list(LOWER_BODY)] >= VISIBLE))


class PoseEstimator:
    """``estimate(rgb, t_ms)`` → the followed person or None. In video mode MediaPipe tracks
    between frames (timestamps must increase); of several people the one nearest to where
    the followed person was is kept, the largest when nobody is followed yet."""

    def __init__(self, video: bool = True, num_poses: int = 2):
        from mediapipe.tasks.python import vision
        from mediapipe.tasks.python.core.base_options import BaseOptions

        mode = vision.RunningMode.VIDEO if video else vision.RunningMode.IMAGE
        options = vision.PoseLandmarkerOptions(
            base_options=BaseOptions(model_asset_path=str(pose_task_path())),
            running_mode=mode, num_poses=num_poses)
        self.landmarker = vision.PoseLandmarker.create_from_options(options)
        self.video = video
        self.followed: np.ndarray | None = None  # image centre of the followed person

    def close(self) -> None:
        self.landmarker.close()

    def __enter__(self) -> PoseEstimator:
        return self

    def __exit__(self, *_) -> None:
        self.close()

    def people(self, rgb: np.ndarray, t_ms: int = 0) -> list[Person]:
        import mediapipe as mp

        image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
        result = (self.landmarker.detect_for_video(image, int(t_ms)) if self.video
                  else self.landmarker.detect(image))
        found = []
        for world, normalised in zip(result.pose_world_landmarks, result.pose_landmarks,
                                     strict=True):
            found.append(Person(
                world=np.array([[p.x, p.y, p.z] for p in world]),
                image=np.array([[p.x, p.y] for p in normalised]),
                visibility=np.array([p.visibility or 0.0 for p in normalised])))
        return found

    def estimate(self, rgb: np.ndarray, t_ms: int = 0) -> Person | None:
        found = self.people(rgb, t_ms)
        if not found:
            return None
        if self.followed is None:
            person = max(found, key=lambda p: p.size)
        else:
            followed = self.followed
            person = min(found, key=lambda p: float(np.linalg.norm(p.centre - followed)))
        self.followed = person.centre
        return person

    def lost(self) -> None:
        """Nobody in the frame: the next person seen is followed afresh."""
        self.followed = None
