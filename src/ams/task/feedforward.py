"""Feedforward PD targets: the joint torques a reference needs, as an offset of the targets.

With BeyondMimic's soft gains (knee kp ≈ 99 N·m/rad) a stance leg replaying its reference
joints sags by its torque/kp — up to a radian on one leg — so a zero action collapses the
robot within a quarter second and a policy must first learn, from scratch, to hold its own
weight. Adding the reference's torques to the targets removes that: the PD law
τ = kp(u − q) − kd q̇ gives the torque τ* at the reference (q*, q̇*) when
u = q* + (τ* + kd q̇*)/kp, so a zero action replays the reference dynamically and the policy
learns only the balance corrections.

τ* comes from contact-consistent inverse dynamics of each frame: M(q)q̈ + c(q, q̇) = Sᵀτ + J_cᵀf
with f the wrenches at the soles the reference has in contact. The six unactuated root rows
fix f (exactly in single support; least-norm split in double support), the joint rows then
give τ. In flight f = 0. Torques are clipped to the motors' effort limits. The offset is a
function of the reference alone, so a deployed student can use it too.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ams.motion import quat
from ams.motion.clip import Clip
from ams.robot import Robot


def reference_torques(robot: Robot, clip: Clip) -> np.ndarray:
    """(T, J) joint torques that reproduce the clip's accelerations with its foot contacts."""
    model = robot.model
    data = mujoco.MjData(model)
    dof = model.jnt_dofadr[model.actuator_trnid[:, 0]]
    sites = [model.site(s).id for s in robot.foot_sites]
    feet = [model.body(b).id for b in robot.foot_bodies]
    qvel = np.concatenate([clip.body_lin_vel_w[:, 0], _local(clip.root_quat,
                                                            clip.body_ang_vel_w[:, 0]),
                           clip.joint_vel], axis=1)
    qacc = np.gradient(qvel, 1.0 / clip.fps, axis=0) if clip.frames > 1 else 0 * qvel
    torques = np.zeros((clip.frames, len(dof)))
    bias = np.zeros(model.nv)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for t in range(clip.frames):
        data.qpos[:3], data.qpos[3:7] = clip.root_pos[t], clip.root_quat[t]
        data.qpos[robot.qpos_adr] = clip.joint_pos[t]
        data.qvel[:] = qvel[t]
        data.qacc[:] = qacc[t]
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fwdVelocity(model, data)
        mujoco.mj_rne(model, data, 1, bias)  # M q̈ + c
        demand = bias - data.qfrc_passive
        rows = []
        for foot, site, body in zip(clip.contacts[t], sites, feet, strict=True):
            if foot:
                mujoco.mj_jac(model, data, jacp, jacr, data.site_xpos[site], body)
                rows += [jacp.copy(), jacr.copy()]
        if rows:
            contact = np.concatenate(rows)  # (6k, nv)
            wrench = np.linalg.lstsq(contact[:, :6].T, demand[:6], rcond=None)[0]
            demand = demand - contact.T @ wrench
        torques[t] = demand[dof]
    return np.clip(torques, -robot.effort_limit, robot.effort_limit)


def feedforward_offsets(robot: Robot, clip: Clip) -> np.ndarray:
    """(T, J) PD target offsets (rad): (τ* + kd q̇*)/kp."""
    return (reference_torques(robot, clip) + robot.kd * clip.joint_vel) / robot.kp


def _local(quat_wxyz: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """World vectors (T, 3) in the frames of unit quaternions (T, 4) wxyz: Rᵀv."""
    return Rotation.from_quat(quat.wxyz_to_xyzw(quat_wxyz)).apply(vec, inverse=True)
