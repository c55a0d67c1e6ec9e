"""Forward kinematics, whole-body CoM and foot positions through MuJoCo, batched over frames."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ams.robot.model import Robot


@dataclass
class Kinematics:
    """Per-frame world poses of every body (pelvis first) and derived points."""

    body_pos: np.ndarray  # (T, B, 3)
    body_quat: np.ndarray  # (T, B, 4) wxyz
    com: np.ndarray  # (T, 3) whole-body centre of mass
    foot_pos: np.ndarray  # (T, 2, 3) foot sole sites [left, right]


def qpos_batch(robot: Robot, root_pos: np.ndarray, root_quat: np.ndarray,
               joint_pos: np.ndarray) -> np.ndarray:
    """Stack (root pose, joint positions in action order) into MuJoCo qpos rows."""
    frames = joint_pos.shape[0]
    qpos = np.zeros((frames, robot.model.nq))
    qpos[:, 0:3] = root_pos
    qpos[:, 3:7] = root_quat
    qpos[:, robot.qpos_adr] = joint_pos
    return qpos


def forward_kinematics(robot: Robot, root_pos: np.ndarray, root_quat: np.ndarray,
                       joint_pos: np.ndarray) -> Kinematics:
    """Body poses, CoM and feet for each frame of (root pose, joints)."""
    model = robot.model
    data = mujoco.MjData(model)
    qpos = qpos_batch(robot, np.asarray(root_pos, float), np.asarray(root_quat, float),
                      np.asarray(joint_pos, float))
    frames = qpos.shape[0]
    nb = model.nbody - 1
    body_pos = np.empty((frames, nb, 3))
    body_quat = np.empty((frames, nb, 4))
    com = np.empty((frames, 3))
    feet = np.empty((frames, 2, 3))
    site_ids = [model.site(s).id for s in robot.foot_sites]
    for t in range(frames):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        body_pos[t] = data.xpos[1:]
        body_quat[t] = data.xquat[1:]
        com[t] = data.subtree_com[1]
        feet[t] = data.site_xpos[site_ids]
    return Kinematics(body_pos, body_quat, com, feet)
