"""Reference trajectories of the three key links, by SE(3) interpolation (Algorithm 1).

Support foot constant; pelvis first shifts over the support foot, then moves to its target
height; the swing foot stays down during the shift, then moves to its target. A CoM
reference and two support regions come along, both from the physical sole:

- the CoM region shrinks continuously from both feet's hull to the support sole during the
  shift and reaches it before the swing foot lifts (Algorithm 1 switches it in one frame,
  which the optimiser can only meet by teleporting the CoM at lift-off);
- the centre-of-pressure region is the hull while both feet are down, the sole after.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg
from scipy.spatial.transform import Rotation, Slerp

from ams.robot import Robot
from ams.robot.dynamics import GRAVITY
from ams.robot.support import sole_corners_world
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
    rect_center: np.ndarray  # (T, 2) centre of the CoM's support region
    rect_extra: np.ndarray  # (T, 2) its extra half-size beyond one sole (double support)
    cop_center: np.ndarray  # (T, 2) centre of the region the centre of pressure may use
    cop_extra: np.ndarray  # (T, 2)
    sole_half: np.ndarray  # (2,) half-size of one sole (axis-aligned, world)
    w_swing_pos: np.ndarray  # (T,) per-frame weight of the swing foot position
    w_swing_rot: np.ndarray  # (T,)


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Rest-to-rest interpolation parameter: smooth starts and stops."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def lipm_shift(cop_path: np.ndarray, height: float, fps: float) -> np.ndarray:
    """The CoM path (T,) whose cart-table centre of pressure c − h·c̈ follows ``cop_path``
    (T,), starting at rest at ``cop_path[0]`` and at rest after the last frame.

    A min-jerk CoM that stops over the support sole needs the centre of pressure far beyond
    the sole while it decelerates (h·c̈ ≈ 0.07 m·s² × m/s² at the G1's CoM height); moving the
    centre of pressure smoothly instead and letting the CoM follow the linear inverted
    pendulum gives a shift that the floor can actually produce. One tridiagonal solve.
    """
    frames = len(cop_path)
    k = height * fps ** 2
    # Unknowns c_1..c_{T−1}; c_0 fixed; c_T = c_{T−1} (rest after the segment).
    n = frames - 1
    if n < 1:
        return cop_path.copy()
    diag = np.full(n, 1.0 + 2.0 * k)
    diag[-1] = 1.0 + k
    off = np.full(n - 1, -k)
    rhs = cop_path[1:].astype(float).copy()
    rhs[0] += k * cop_path[0]
    bands = np.zeros((3, n))
    bands[0, 1:], bands[1], bands[2, :-1] = off, diag, off
    out = np.empty(frames)
    out[0] = cop_path[0]
    out[1:] = scipy.linalg.solve_banded((1, 1), bands, rhs)
    return out


def sole_box(robot: Robot, foot_pos: np.ndarray, foot_mat: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """World-axis-aligned box (centre (2,), half-size (2,)) around one foot's sole."""
    corners = sole_corners_world(robot, foot_pos, foot_mat)
    low, high = corners.min(0), corners.max(0)
    return 0.5 * (low + high), 0.5 * (high - low)


def support_region(robot: Robot, data: mujoco.MjData, sup_body: int, swing_body: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The support sole's box, and the box around both soles (their hull for parallel feet).

    Returns (single-support centre, double-support centre, double-support extra half-size,
    one sole's half-size).
    """
    single, half = sole_box(robot, data.xpos[sup_body], data.xmat[sup_body].reshape(3, 3))
    other, _ = sole_box(robot, data.xpos[swing_body], data.xmat[swing_body].reshape(3, 3))
    double = 0.5 * (single + other)
    return single, double, 0.5 * np.abs(single - other), half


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
    u_shift = lipm_shift(min_jerk(t / max(cfg.settle_frames - 1, 1)),
                         data.subtree_com[1, 2] / GRAVITY, cfg.fps)
    u_move = min_jerk((t - shift + 1) / max(frames - shift, 1))

    sup_pos = np.tile(data.site_xpos[sites[sup_i]], (frames, 1))
    sup_mat = np.tile(data.site_xmat[sites[sup_i]].reshape(3, 3), (frames, 1, 1))
    sw0 = data.site_xpos[sites[1 - sup_i]].copy()
    swing_pos = sw0 + u_move[:, None] * (sample.swing_target_pos - sw0)
    r0 = Rotation.from_matrix(data.site_xmat[sites[1 - sup_i]].reshape(3, 3))
    r1 = Rotation.from_quat(np.r_[sample.swing_target_quat[1:], sample.swing_target_quat[0]])
    swing_mat = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))(u_move).as_matrix()

    single_c, double_c, double_extra, sole_half = support_region(
        robot, data, bodies[sup_i], bodies[1 - sup_i])
    p0 = data.xpos[1].copy()
    pelvis_pos = np.tile(p0, (frames, 1))
    pelvis_pos[:, :2] = p0[:2] + u_shift[:, None] * (single_c - p0[:2])
    pelvis_pos[:, 2] = p0[2] + u_move * (sample.pelvis_height - p0[2])
    pelvis_mat = np.tile(data.xmat[1].reshape(3, 3), (frames, 1, 1))
    com0 = data.subtree_com[1, :2].copy()
    com_xy = com0 + u_shift[:, None] * (single_c - com0)

    single = t >= shift
    # The CoM's region slides from the hull onto the support sole with the CoM reference.
    u_region = np.clip(u_shift, 0.0, 1.0)[:, None]
    rect_center = double_c + u_region * (single_c - double_c)
    rect_extra = (1.0 - u_region) * double_extra
    cop_center = np.where(single[:, None], single_c, double_c)
    cop_extra = np.where(single[:, None], 0.0, double_extra)
    # While both feet are down the swing foot is a support too; towards the end it must arrive.
    ramp = cfg.w_swing_pos + (cfg.w_swing_final - cfg.w_swing_pos) * u_move**3
    w_pos = np.where(single, ramp, cfg.w_support_pos)
    w_rot = np.where(single, cfg.w_swing_rot, cfg.w_support_rot)
    return References(sup_pos, sup_mat, swing_pos, swing_mat, pelvis_pos, pelvis_mat, com_xy,
                      single, rect_center, rect_extra, cop_center,
                      np.broadcast_to(cop_extra, (frames, 2)).copy(), sole_half, w_pos, w_rot)
