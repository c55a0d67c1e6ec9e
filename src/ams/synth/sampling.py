"""Per-clip random draws: support foot, swing-foot target pose, pelvis height, initial pose.

The initial pose is biased to natural lower-limb postures: both legs share one knee bend with
hip and ankle pitch chosen so the soles stay flat, and the stance width varies by hip roll
(compensated at the ankle). Upper-body joints are random around the default pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ams.motion import quat
from ams.robot import Robot
from ams.synth.config import SynthConfig
from ams.synth.limits import generator_limits

LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")


@dataclass
class Sample:
    """What one clip is asked to do, in world coordinates."""

    support: str  # "left" or "right"
    qpos_init: np.ndarray  # (nq,) both feet flat on the floor
    swing_target_pos: np.ndarray  # (3,) swing sole site
    swing_target_quat: np.ndarray  # (4,) wxyz swing foot orientation
    pelvis_height: float

    @property
    def swing(self) -> str:
        return "right" if self.support == "left" else "left"


def clip_rng(seed: int, index: int) -> np.random.Generator:
    """The RNG of clip ``index``: independent of workers, batch order and resumes."""
    return np.random.default_rng([int(seed), int(index)])


def _joint(robot: Robot, name: str) -> int:
    return robot.joint_names.index(name)


def lowest_point_z(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """Lowest z of capsule/sphere collision geoms (the G1's only collision shapes)."""
    z = data.geom_xpos[geoms, 2]
    axis_z = data.geom_xmat[geoms, 8]
    half = np.where(model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_CAPSULE,
                    model.geom_size[geoms, 1], 0.0)
    return z - np.abs(half * axis_z) - model.geom_size[geoms, 0]


def initial_pose(robot: Robot, cfg: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """A flat-footed, symmetric leg posture standing on the floor, random upper body."""
    model = robot.model
    joints = robot.default_joint_pos.copy()
    leg = {f"{side}_{j}_joint" for side in ("left", "right") for j in LEG_JOINTS}
    low, high = generator_limits(robot, cfg).T
    for j, name in enumerate(robot.joint_names):
        if name in leg:
            continue
        half = 0.5 * (high[j] - low[j]) * cfg.upper_body_scale
        scale = 0.3 if name.startswith("waist") else 1.0
        joints[j] = np.clip(joints[j] + scale * half * rng.uniform(-1, 1), low[j], high[j])
    knee = rng.uniform(*cfg.knee_bend)
    hip_pitch = -knee * rng.uniform(0.4, 0.55)
    roll = rng.uniform(*cfg.stance_roll)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        joints[_joint(robot, f"{side}_knee_joint")] = knee
        joints[_joint(robot, f"{side}_hip_pitch_joint")] = hip_pitch
        joints[_joint(robot, f"{side}_ankle_pitch_joint")] = -(hip_pitch + knee)
        joints[_joint(robot, f"{side}_hip_roll_joint")] = sign * roll
        joints[_joint(robot, f"{side}_ankle_roll_joint")] = -sign * roll
    joints = np.clip(joints, low, high)
    qpos = np.zeros(model.nq)
    qpos[3] = 1.0
    qpos[robot.qpos_adr] = joints
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    feet = np.array([g for g in range(model.ngeom)
                     if model.body(model.geom_bodyid[g]).name in robot.foot_bodies
                     and model.geom_contype[g]])
    qpos[2] = -lowest_point_z(model, data, feet).min()
    return qpos


def sample_clip(robot: Robot, cfg: SynthConfig, rng: np.random.Generator) -> Sample:
    """Draw one clip's task; the support foot is left or right with equal odds."""
    support = "left" if rng.random() < 0.5 else "right"
    qpos = initial_pose(robot, cfg, rng)
    data = mujoco.MjData(robot.model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(robot.model, data)
    side = 1.0 if support == "right" else -1.0  # the swing foot's side (+y is left)
    sup_site = robot.model.site(robot.foot_sites[0 if support == "left" else 1]).id
    swing_site = robot.model.site(robot.foot_sites[1 if support == "left" else 0]).id
    offset = np.array([rng.uniform(*cfg.swing_x), side * rng.uniform(*cfg.swing_abs_y),
                       rng.uniform(*cfg.swing_z)])
    target_pos = data.site_xpos[sup_site].copy() + offset
    target_pos[2] = offset[2]
    rot = Rotation.from_euler("xyz", rng.uniform(-1, 1, 3) * np.array(cfg.swing_rot))
    start = Rotation.from_matrix(data.site_xmat[swing_site].reshape(3, 3))
    target_quat = quat.xyzw_to_wxyz((rot * start).as_quat())
    return Sample(support, qpos, target_pos, target_quat,
                  float(rng.uniform(*cfg.pelvis_height)))
