"""The video frame beside the robot: an MP4 rendered after the session (rendering is not
timed with the loop), MuJoCo offscreen as `ams render` does."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ams.atomic import atomic_write
from ams.robot import Robot
from ams.teleop.frames import video_frames


def side_by_side_video(video: Path, frame_t: list[float], robot_qpos: np.ndarray, dt: float,
                       robot: Robot, out: Path, width: int | None, height: int | None,
                       panel_height: int = 360) -> Path:
    import av
    import mujoco

    from ams.view.render import _renderer

    model = robot.model
    data = mujoco.MjData(model)
    first = next(video_frames(video, width, height, 1))[1]
    panel_width = int(round(first.shape[1] * panel_height / first.shape[0])) // 2 * 2
    renderer = _renderer(model, panel_width, panel_height)
    camera = mujoco.MjvCamera()
    camera.distance, camera.elevation, camera.azimuth = 3.0, -10.0, 180.0
    t0 = frame_t[0]
    fps = max(1, round((len(frame_t) - 1) / max(frame_t[-1] - t0, 1e-6)))
    with atomic_write(out) as handle:
        container = av.open(handle, mode="w", format="mp4")
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = 2 * panel_width, panel_height, "yuv420p"
        for (t, rgb) in video_frames(video, width, height, len(frame_t)):
            k = min(int(round((t - t0) / dt)), len(robot_qpos) - 1)
            data.qpos[:] = robot_qpos[k]
            mujoco.mj_forward(model, data)
            camera.lookat[:] = data.qpos[:3]
            renderer.update_scene(data, camera)
            robot_image = renderer.render()
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            left = frame.reformat(width=panel_width, height=panel_height).to_ndarray(
                format="rgb24")
            # uint8 stated for the checker: av 18's to_ndarray returns an untyped array.
            both = np.concatenate([left, robot_image], axis=1).astype(np.uint8, copy=False)
            for packet in stream.encode(av.VideoFrame.from_ndarray(both, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
        container.close()
    return out
