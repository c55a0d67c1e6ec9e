"""`ams bench teleop`: frames/s and frame-to-action latency of the whole teleoperation loop on
a real recording, against the pose estimator alone on the same frames in the same run."""

from __future__ import annotations

import time
from pathlib import Path

from ams.assets import sample_video
from ams.deploy.policy_file import load_policy_file
from ams.robot import load_robot
from ams.teleop.estimator import PoseEstimator, posed_frames
from ams.teleop.frames import video_frames
from ams.teleop.run import percentile_summary
from ams.teleop.session import Teleop, check_streamable

TARGET_FPS = 30.0
TARGET_P99_MS = 100.0


def bench_teleop(policy_path: Path, video: Path | None = None, frames: int = 300,
                 width: int = 640, height: int = 480, skip: int = 150) -> dict:
    """``skip``: frames left out first (vtest.avi's first 16 s show no one close enough).
    Frames are decoded beforehand (not timed); each estimator sees one frame first, at
    time 0, the timed ones after it."""
    video = video or sample_video()
    decoded = list(video_frames(video, width, height, skip + frames))[skip:]
    t0 = decoded[0][0] - 0.1
    decoded = [(t - t0, rgb) for t, rgb in decoded]  # video mode: times after the warm-up
    warm_up = decoded[0][1]  # MediaPipe sets its graph up on the first frame (~2 s)
    with PoseEstimator(video=True) as estimator:
        estimator.estimate(warm_up, 0)
        start = time.perf_counter()
        alone = []
        for t, rgb in decoded:
            begin = time.perf_counter()
            estimator.estimate(rgb, int(round(t * 1000)))
            alone.append((time.perf_counter() - begin) * 1e3)
        estimator_s = time.perf_counter() - start
    policy = load_policy_file(policy_path)
    check_streamable(policy)
    with PoseEstimator(video=True) as estimator:
        estimator.estimate(warm_up, 0)
        estimator.followed = None
        session = Teleop(policy, load_robot(policy.robot), estimator)
        start = time.perf_counter()
        for t, _, person, pose_s, arrived in posed_frames(iter(decoded), estimator):
            session.on_pose(t, person, pose_s, arrived)
        loop_s = time.perf_counter() - start
    latency = [x["frame_to_action_ms"] for x in session.records.latency]
    fps, estimator_fps = len(decoded) / loop_s, len(decoded) / estimator_s
    summary = percentile_summary(latency)
    return {
        "video": str(video), "frames": len(decoded), "width": width, "height": height,
        "source_fps": len(decoded) / max(decoded[-1][0] - decoded[0][0], 1e-9),
        "policy_steps": len(session.records.ref_qpos),
        "frames_with_a_person": sum(s != "no person: holding the standing pose"
                                    for s in session.records.status),
        "frames_per_s": fps, "estimator_frames_per_s": estimator_fps,
        "ratio_to_estimator": fps / estimator_fps,
        "frame_to_action_ms": summary, "estimator_ms": percentile_summary(alone),
        "target_frames_per_s": TARGET_FPS, "target_p99_ms": TARGET_P99_MS,
    }
