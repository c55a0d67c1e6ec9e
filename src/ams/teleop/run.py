"""`ams teleop`: a video file or a camera through the session, and its output folder:
the human landmarks, the reference clip, the rollout, a side-by-side MP4 and latencies."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ams.atomic import atomic_write, write_text_atomic
from ams.deploy.policy_file import load_policy_file
from ams.errors import AmsError
from ams.robot import load_robot
from ams.teleop.estimator import PoseEstimator, posed_frames
from ams.teleop.frames import camera_frames, open_video, video_frames
from ams.teleop.session import Teleop, TeleopConfig, check_streamable


def percentile_summary(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "mean": float("nan")}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "mean": float(v.mean())}


def run_teleop(policy_path: Path, video: Path | None = None, camera: int | None = None,
               out: Path | None = None, max_frames: int | None = None,
               width: int | None = None, height: int | None = None,
               side_by_side: bool = True, progress=print) -> dict:
    if (video is None) == (camera is None):
        raise AmsError("give one of --video FILE or --camera N")
    if video is not None:
        open_video(video)[0].close()  # a bad file is refused before anything loads
    policy = load_policy_file(policy_path)
    check_streamable(policy)
    robot = load_robot(policy.robot)
    frames = (video_frames(video, width, height, max_frames) if video is not None
              else camera_frames(camera or 0, width or 640, height or 480, max_frames))
    statuses: dict[str, int] = {}
    last = None
    with PoseEstimator(video=True) as estimator:
        session = Teleop(policy, robot, estimator, TeleopConfig())
        start = time.perf_counter()
        decode = []
        fetched = time.perf_counter()
        for t, _, person, pose_s, arrived in posed_frames(frames, estimator):
            decode.append((time.perf_counter() - fetched) * 1e3)
            status = session.on_pose(t, person, pose_s, arrived)
            statuses[status] = statuses.get(status, 0) + 1
            if status != last:
                progress(f"{t:7.2f} s  {status}")
                last = status
            fetched = time.perf_counter()
        wall = time.perf_counter() - start
    r = session.records
    if not r.frame_t:
        raise AmsError(f"{video if video is not None else f'camera {camera}'}: no frames")
    summary = {
        "policy": str(policy_path), "source": str(video) if video else f"camera {camera}",
        "frames": len(r.frame_t), "policy_steps": len(r.ref_qpos),
        "seconds_of_video": r.frame_t[-1] - r.frame_t[0], "wall_s": wall,
        "frames_per_s": len(r.frame_t) / wall, "statuses": statuses,
        "frame_to_action_ms": percentile_summary([x["frame_to_action_ms"] for x in r.latency]),
        "pose_ms": percentile_summary([x["pose_ms"] for x in r.latency]),
        "retarget_ms": percentile_summary([x["retarget_ms"] for x in r.latency]),
        "policy_ms": percentile_summary([x["policy_ms"] for x in r.latency]),
        "wait_for_frame_ms": percentile_summary(decode),
        "root_signal": "hip-centred landmarks: pelvis orientation and height, no travel",
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / "landmarks.npz") as handle:
            np.savez(handle, t=np.array(r.frame_t), world=np.stack(r.world),
                     image=np.stack(r.image), status=np.array(r.status))
        session.reference_clip().save(out / "reference.npz")
        with atomic_write(out / "rollout.npz") as handle:
            np.savez(handle, qpos=np.stack(r.robot_qpos), ref_qpos=np.stack(r.ref_qpos),
                     dt=session.dt)
        write_text_atomic(out / "latency.json", json.dumps(
            {**summary, "per_frame": r.latency}, indent=1) + "\n")
        if side_by_side and video is not None:
            from ams.teleop.render import side_by_side_video

            side_by_side_video(video, r.frame_t, np.stack(r.robot_qpos), session.dt,
                               robot, out / "side_by_side.mp4", width, height)
    return summary
