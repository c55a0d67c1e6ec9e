"""Reference trajectories of the three key links, by SE(3) interpolation (Algorithm 1).

Support foot constant; pelvis first shifts over the support foot, then moves to its target
height; the swing foot stays down during the shift, then moves to its target. A CoM
reference and the support rectangle (both feet's hull while both are down) come along.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ams.robot import Robot
from ams.synth.config import SynthConfig
from ams.synth.sampling import Sample


@dataclass
class References:
    """Per-frame targets (T frames) and the support region, world frame."""

    support_pos: np.ndarray  # (T, 3) support sole site
    support_mat: np.ndarray  # (T, 3, 3)
    swing_pos: np.ndarray  # (T, 3)
    swing_mat: np.ndarray  # (T, 3, 3)
    pelvis_pos: np.ndarray  # (T, 3)
    pelvis_mat: np.ndarray  # (T, 3, 3)
    com_xy: np.ndarray  # (T, 2)
    single: np.ndarray  # (T,) bool: swing foot off the floor
    rect_center: np.ndarray  # (T, 2) centre of the support region
    rect_extra: np.ndarray  # (T, 2) extra half-size beyond the foot rectangle (double support)
    w_swing_pos: np.ndarray  # (T,) per-frame weight of the swing foot position
    w_swing_rot: np.ndarray  # (T,)


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Rest-to-rest interpolation parameter: smooth starts and stops."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def support_region(ankle_sup: np.ndarray, ankle_swing: np.ndarray, cfg: SynthConfig
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rectangle centre (support ankle + x offset), and the hull of both feet's rectangles.

    Returns (single-support centre, double-support centre, double-support extra half-size).
    """
    single = ankle_sup[:2] + np.array([cfg.rect_offset_x, 0.0])
    other = ankle_swing[:2] + np.array([cfg.rect_offset_x, 0.0])
    double = 0.5 * (single + other)
    return single, double, 0.5 * np.abs(single - other)


def build_references(robot: Robot, cfg: SynthConfig, sample: Sample) -> References:
    """SE(3) references over the init→target segment."""
    model = robot.model
    data = mujoco.MjData(model)
    data.qpos[:] = sample.qpos_init
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    sup_i = 0 if sample.support == "left" else 1
    sites = [model.site(s).id for s in robot.foot_sites]
    bodies = [model.body(b).id for b in robot.foot_bodies]
    frames, shift = cfg.frames, cfg.shift_frames
    t = np.arange(frames)
    u_shift = min_jerk(t / max(shift - 1, 1))
    u_move = min_jerk((t - shift + 1) / max(frames - shift, 1))

    sup_pos = np.tile(data.site_xpos[sites[sup_i]], (frames, 1))
    sup_mat = np.tile(data.site_xmat[sites[sup_i]].reshape(3, 3), (frames, 1, 1))
    sw0 = data.site_xpos[sites[1 - sup_i]].copy()
    swing_pos = sw0 + u_move[:, None] * (sample.swing_target_pos - sw0)
    r0 = Rotation.from_matrix(data.site_xmat[sites[1 - sup_i]].reshape(3, 3))
    r1 = Rotation.from_quat(np.r_[sample.swing_target_quat[1:], sample.swing_target_quat[0]])
    swing_mat = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))(u_move).as_matrix()

    single_c, double_c, double_extra = support_region(
        data.xpos[bodies[sup_i]], data.xpos[bodies[1 - sup_i]], cfg)
    p0 = data.xpos[1].copy()
    pelvis_pos = np.tile(p0, (frames, 1))
    pelvis_pos[:, :2] = p0[:2] + u_shift[:, None] * (single_c - p0[:2])
    pelvis_pos[:, 2] = p0[2] + u_move * (sample.pelvis_height - p0[2])
    pelvis_mat = np.tile(data.xmat[1].reshape(3, 3), (frames, 1, 1))
    com0 = data.subtree_com[1, :2].copy()
    com_xy = com0 + u_shift[:, None] * (single_c - com0)

    single = t >= shift
    rect_center = np.where(single[:, None], single_c, double_c)
    rect_extra = np.where(single[:, None], 0.0, double_extra)
    # While both feet are down the swing foot is a support too; towards the end it must arrive.
    ramp = cfg.w_swing_pos + (cfg.w_swing_final - cfg.w_swing_pos) * u_move**3
    w_pos = np.where(single, ramp, cfg.w_support_pos)
    w_rot = np.where(single, cfg.w_swing_rot, cfg.w_support_rot)
    return References(sup_pos, sup_mat, swing_pos, swing_mat, pelvis_pos, pelvis_mat, com_xy,
                      single, rect_center, rect_extra, w_pos, w_rot)


def rect_distance(com_xy: np.ndarray, center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """d_t = ‖max(0, |p − c| − s)‖: the CoM projection's distance to the rectangle."""
    return np.linalg.norm(np.maximum(0.0, np.abs(com_xy - center) - half), axis=-1)
