"""`ams render`: the viewer's scene (robot, reference ghost) rendered offscreen by MuJoCo
into an H.264 MP4, for reports and the README. Needs an offscreen OpenGL: EGL (set by
`ams` unless MUJOCO_GL says otherwise) or OSMesa."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ams.atomic import atomic_write
from ams.errors import AmsError
from ams.view.content import Content, Track
from ams.view.scene import GhostScene

CAMERA_DISTANCE_M = 3.0
CAMERA_AZIMUTH_DEG = 135.0  # from the front left of a robot facing +x
CAMERA_ELEVATION_DEG = -15.0
HEADLIGHT_AMBIENT = 0.45  # the scene's own lights leave a headless render dim


def pick_track(content: Content, clip: str | None) -> Track:
    """The named clip, else the first (a rollout first, where the path has one)."""
    if not content.tracks:
        raise AmsError(f"{content.path}: no clips to render")
    if clip is None:
        return next((t for t in content.tracks if t.qpos is not None), content.tracks[0])
    for track in content.tracks:
        if track.name == clip:
            return track
    names = ", ".join(t.name for t in content.tracks[:8])
    raise AmsError(f"{content.path}: no clip {clip!r} (it has {names}"
                   f"{', ...' if len(content.tracks) > 8 else ''})")


def _renderer(model, width: int, height: int):
    import mujoco

    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # no GL library, no display, a framebuffer too small
        raise AmsError(f"no offscreen OpenGL for MuJoCo (MUJOCO_GL="
                       f"{os.environ.get('MUJOCO_GL', 'unset')}): {exc}. Install EGL "
                       "(Debian: libegl1 libegl-mesa0) or OSMesa (libosmesa6) and set "
                       "MUJOCO_GL=egl or osmesa") from None


def render_video(content: Content, out: Path, clip: str | None = None, width: int = 640,
                 height: int = 480, fps: float = 30.0, seconds: float | None = None) -> Path:
    """Render one clip (its rollout beside the reference ghost, if it has one) to ``out``;
    the file appears only once complete."""
    import av
    import mujoco

    if width % 2 or height % 2 or width < 16 or height < 16:
        raise AmsError(f"--width and --height must be even and ≥ 16, got {width}×{height}")
    track = pick_track(content, clip)
    scene = GhostScene(track.robot, ghost=track.qpos is not None)
    renderer = _renderer(scene.model, width, height)
    scene.model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT
    camera = mujoco.MjvCamera()  # free, its look-at point moved onto the pelvis each frame
    camera.distance, camera.azimuth, camera.elevation = (
        CAMERA_DISTANCE_M, CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG)
    duration = track.seconds if seconds is None else min(seconds, track.seconds)
    frames = np.minimum(np.round(np.arange(0.0, duration + 1e-9, 1.0 / fps) * track.fps),
                        track.frames - 1).astype(int)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_write(out) as handle:
            container = av.open(handle, mode="w", format="mp4")
            stream = container.add_stream("libx264", rate=int(round(fps)))
            stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
            for frame in frames:
                robot = track.qpos[frame] if track.qpos is not None else None
                data = scene.pose(robot, track.ref_qpos[frame])
                camera.lookat[:] = data.xpos[1]  # the robot's pelvis
                renderer.update_scene(data, camera)
                image = av.VideoFrame.from_ndarray(renderer.render(), format="rgb24")
                for packet in stream.encode(image):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
            container.close()
    finally:
        renderer.close()
    return out
