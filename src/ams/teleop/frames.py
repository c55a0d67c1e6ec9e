"""Frames from a video file (PyAV) or a camera (OpenCV), as RGB arrays with their times."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ams.errors import AmsError


def open_video(path: Path):
    """The PyAV container and its video stream, or one line saying what is wrong."""
    import av

    if not path.is_file():
        raise AmsError(f"{path}: no such video file")
    try:
        container = av.open(str(path))
        return container, container.streams.video[0]
    except (av.error.FFmpegError, IndexError, UnicodeDecodeError) as exc:
        raise AmsError(f"{path}: not a video ({type(exc).__name__})") from None


def video_frames(path: Path, width: int | None = None, height: int | None = None,
                 max_frames: int | None = None) -> Iterator[tuple[float, np.ndarray]]:
    """(seconds, RGB) of each frame, optionally scaled to ``width``×``height``."""
    container, stream = open_video(path)
    rate = float(stream.average_rate or 30)
    with container:
        for i, frame in enumerate(container.decode(stream)):
            if max_frames is not None and i >= max_frames:
                break
            if width and height:
                frame = frame.reformat(width=width, height=height)
            t = float(frame.time) if frame.time is not None else i / rate
            yield t, frame.to_ndarray(format="rgb24")


def camera_frames(index: int, width: int = 640, height: int = 480,
                  max_frames: int | None = None) -> Iterator[tuple[float, np.ndarray]]:
    """Live frames of camera ``index`` with their arrival times."""
    import time

    import cv2

    capture = cv2.VideoCapture(index)
    if not capture.isOpened():
        raise AmsError(f"camera {index}: cannot be opened")
    capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
    capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
    start = time.monotonic()
    try:
        count = 0
        while max_frames is None or count < max_frames:
            ok, bgr = capture.read()
            if not ok:
                break
            yield time.monotonic() - start, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            count += 1
    finally:
        capture.release()
