"""A PNG contact sheet of a few clips: side and top views with skeleton, CoM track and the
support sole (ams.robot.support), because people look rather than read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Polygon
from scipy.spatial.transform import Rotation

from ams.motion import quat
from ams.motion.clip import Clip
from ams.plotting import plt, save_figure
from ams.robot import load_robot
from ams.robot.kinematics import forward_kinematics
from ams.robot.support import sole_corners_world
from ams.synth.config import SynthConfig


def _skeleton(ax, points: np.ndarray, parents: np.ndarray, dims: tuple[int, int], color: str,
              alpha: float) -> None:
    for child, parent in enumerate(parents):
        if parent >= 0:
            ax.plot(points[[parent, child], dims[0]], points[[parent, child], dims[1]], "-",
                    color=color, lw=1.2, alpha=alpha)


def contact_sheet(clips: list[Clip], path: Path, cfg: SynthConfig | None = None) -> Path:
    """Two panels per clip (side x–z, top x–y); the key frames fade from start to target."""
    cfg = cfg or SynthConfig()
    rows = max(1, len(clips))
    fig, axes = plt.subplots(rows, 2, figsize=(8, 3.2 * rows), squeeze=False)
    for row, clip in enumerate(clips):
        robot = load_robot(clip.robot)
        model = robot.model
        parents = np.array([model.body_parentid[b] - 1 for b in range(1, model.nbody)])
        kin = forward_kinematics(robot, clip.root_pos, clip.root_quat, clip.joint_pos)
        sup = 0 if clip.support_foot == "left" else 1
        target = min(cfg.frames, clip.frames) - 1
        keys = np.linspace(0, target, 4).astype(int)
        for col, dims, title in ((0, (0, 2), "side (x–z)"), (1, (0, 1), "top (x–y)")):
            ax = axes[row, col]
            for k, t in enumerate(keys):
                _skeleton(ax, clip.body_pos_w[t], parents, dims, "tab:blue",
                          0.25 + 0.75 * k / max(len(keys) - 1, 1))
            ax.plot(kin.com[:, dims[0]], kin.com[:, dims[1]], "-", color="tab:red", lw=1.5,
                    label="CoM")
            if col == 1:
                foot = robot.body_index(robot.foot_bodies[sup])
                corners = sole_corners_world(robot, clip.body_pos_w[0, foot],
                                             Rotation.from_quat(quat.wxyz_to_xyzw(
                                                 clip.body_quat_w[0, foot])).as_matrix())
                ax.add_patch(Polygon(corners, closed=True, fill=False, color="tab:green",
                                     lw=1.5, label="support sole"))
            else:
                ax.axhline(0.0, color="0.5", lw=0.8)
            ax.set_aspect("equal")
            ax.set_title(f"{clip.name} · {clip.support_foot} support · {title}", fontsize=7)
            ax.tick_params(labelsize=6)
        axes[row, 1].legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)
