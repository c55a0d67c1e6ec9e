"""3D human pose from RGB frames: MediaPipe's PoseLandmarker (BlazePose full), metric world
landmarks centred on the hips, and one person followed from frame to frame."""

from __future__ import annotations

from collections.abc import Iterator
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
        if not found:  # nobody: the next person seen is followed afresh
            self.followed = None
            return None
        if self.followed is None:
            person = max(found, key=lambda p: p.size)
        else:
            followed = self.followed
            person = min(found, key=lambda p: float(np.linalg.norm(p.centre - followed)))
        self.followed = person.centre
        return person


def posed_frames(frames: Iterator[tuple[float, np.ndarray]], estimator: PoseEstimator,
                 depth: int = 2) -> Iterator[tuple[float, np.ndarray, Person | None, float,
                                                   float]]:
    """(t, rgb, person, pose seconds, arrival time) with decoding and pose estimation on a
    worker thread, so they overlap the retargeting and the policy of the previous frame
    (both release the GIL: PyAV's decoder, MediaPipe's C API)."""
    import contextlib
    import queue
    import threading
    import time

    done = object()
    out: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for t, rgb in frames:
                if stop.is_set():
                    break
                arrived = time.perf_counter()
                person = estimator.estimate(rgb, int(round(t * 1000)))
                out.put((t, rgb, person, time.perf_counter() - arrived, arrived))
        except BaseException as exc:  # handed to the consumer, raised there
            out.put(exc)
        out.put(done)

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    try:
        while (item := out.get()) is not done:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while worker.is_alive():  # let it finish its frame and exit
            with contextlib.suppress(queue.Empty):
                out.get(timeout=0.1)
