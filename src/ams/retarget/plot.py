"""Preview PNG: a few frames of the scaled human and the retargeted G1, side by side."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from ams.plotting import plt, save_figure
from ams.retarget.skeletons import KEYPOINT_PARENTS, KEYPOINTS


def _robot_points(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    out = []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out.append(data.xpos[1:].copy())
    return np.array(out)


def _lateral(points: np.ndarray, left: int, right: int) -> np.ndarray:
    """Each point's coordinate along the hips' horizontal left axis (a front view)."""
    axis = points[left] - points[right]
    axis[2] = 0.0
    axis /= max(float(np.linalg.norm(axis)), 1e-9)
    return (points - points[0]) @ axis


def save_preview(path: Path, model: mujoco.MjModel, human: np.ndarray, qpos: np.ndarray,
                 title: str, columns: int = 4, labels: np.ndarray | None = None) -> Path:
    """Front views (centred on the pelvis) of ``columns`` evenly spaced frames.

    ``labels`` are the frame numbers to print (the source's, when only kept frames are drawn).
    """
    frames = np.linspace(0, len(qpos) - 1, columns).round().astype(int)
    robot = _robot_points(model, qpos[frames])
    parents = model.body_parentid[1:] - 1
    fig, axes = plt.subplots(1, 2 * columns, figsize=(2.0 * 2 * columns, 3.2), sharey=True)
    hips = {"human": (KEYPOINTS.index("left_hip"), KEYPOINTS.index("right_hip")),
            "G1": (model.body("left_hip_roll_link").id - 1,
                   model.body("right_hip_roll_link").id - 1)}
    bones_h = [(KEYPOINTS.index(k), KEYPOINTS.index(p)) for k, p in KEYPOINT_PARENTS.items()
               if p is not None]
    for c, t in enumerate(frames):
        for side, (points, bones, color, label) in enumerate((
                (human[t], bones_h, "tab:orange", "human"),
                (robot[c], [(b, p) for b, p in enumerate(parents) if p >= 0], "tab:blue",
                 "G1"))):
            ax = axes[2 * c + side]
            u = _lateral(points, *hips[label])
            for a, b in bones:
                ax.plot(u[[a, b]], points[[a, b], 2], color=color, lw=2)
            ax.axhline(0.0, color="0.5", lw=1)
            ax.set_xlim(-0.6, 0.6)
            ax.set_ylim(-0.05, 1.6)
            ax.set_aspect("equal")
            ax.set_title(f"{label} f{t if labels is None else labels[t]}", fontsize=8)
            ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=80)
