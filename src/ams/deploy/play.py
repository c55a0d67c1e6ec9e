"""Sim2sim from the ONNX file alone: MuJoCo, onnxruntime and numpy, no torch, no task code.

The observation is rebuilt from the file's metadata and MuJoCo's state the way a robot
would build it: joint encoders, the pelvis IMU (angular velocity, gravity direction), the
last action, and the reference clip relative to the robot (and, for a policy that observes
the base state, MuJoCo's exact values or, with ``estimator="kinematic"``, the
kinematic-inertial filter a real robot runs on its IMU and encoders). PD targets go to
MuJoCo's position actuators at the control period; the physics runs at the MJCF's timestep.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ams.deploy.estimator import BaseEstimator, simulated_imu
from ams.deploy.layout import layout_size
from ams.deploy.observation import Estimate, Reference, StudentObservation, quat_matrices
from ams.deploy.policy_file import PolicyFile, check_robot
from ams.errors import AmsError
from ams.evaluate.metrics import Rollout, joint_overrun
from ams.motion.clip import Clip
from ams.robot import Robot
from ams.robot.model import derive_after_substeps, latency_substeps, stiffen_joint_limits
from ams.task.config import ObservationConfig

# Measured foot contact, for the contact-mismatch metric: the task's own threshold.
CONTACT_THRESHOLD_N = ObservationConfig().contact_threshold_n
ESTIMATORS = ("perfect", "kinematic")  # a base-state policy's: MuJoCo's values, or the filter's


class Player:
    """One robot in MuJoCo driven by an exported student policy along one clip."""

    def __init__(self, policy: PolicyFile, robot: Robot, estimator: str = "perfect",
                 latency_ms: float = 0.0, stiff_limits: bool = False):
        if estimator not in ESTIMATORS:
            raise AmsError(f"estimator {estimator!r}: choose one of {', '.join(ESTIMATORS)}")
        if policy.kind != "student":
            raise AmsError(f"{policy.path}: a {policy.kind} policy needs privileged state; "
                           "ams play runs exported students")
        if policy.action_offset not in ("reference", "default"):
            raise AmsError(f"{policy.path}: action offset {policy.action_offset!r} is not "
                           "supported by ams play")
        check_robot(policy, robot.name, robot.joint_names, robot.body_names)
        self.policy, self.robot = policy, robot
        self.model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))  # the MJCF alone
        self.model.actuator_gainprm[:, 0] = policy.kp
        self.model.actuator_biasprm[:, 1] = -policy.kp
        self.model.actuator_biasprm[:, 2] = -policy.kd
        if stiff_limits:
            stiffen_joint_limits(self.model)
        self.data = mujoco.MjData(self.model)
        self.decimation = round(policy.control_period_s / self.model.opt.timestep)
        if abs(self.decimation * self.model.opt.timestep - policy.control_period_s) > 1e-9:
            raise AmsError(f"{policy.path}: control period {policy.control_period_s} s is "
                           f"not a multiple of the model's {self.model.opt.timestep} s")
        # Physics steps of each period before the policy's new targets act (a robot's
        # command latency; the previous targets hold until then).
        self.latency = latency_substeps(latency_ms, self.model.opt.timestep, self.decimation)
        self.qadr = robot.qpos_adr
        self.vadr = self.model.jnt_dofadr[self.model.actuator_trnid[:, 0]]
        self.tracked = [robot.body_index(b) for b in policy.body_names]
        self.anchor = robot.body_index(policy.anchor_body)
        self.feet = [robot.body_index(b) for b in robot.foot_bodies]
        self.obs_size = layout_size(policy.layout)
        self.observation = StudentObservation(policy)
        self.filter = BaseEstimator(robot, policy.anchor_body) if \
            estimator == "kinematic" and self.observation.base_state else None

    def reset(self, clip: Clip) -> np.ndarray:
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
        low, high = self.robot.joint_limits[:, 0], self.robot.joint_limits[:, 1]
        d.qpos[:3] = clip.root_pos[0]
        d.qpos[3:7] = clip.root_quat[0]
        d.qpos[self.qadr] = np.clip(clip.joint_pos[0], low, high)
        d.qvel[:3] = clip.body_lin_vel_w[0, 0]
        d.qvel[3:6] = quat_matrices(clip.root_quat[0]).T @ clip.body_ang_vel_w[0, 0]
        d.qvel[self.vadr] = clip.joint_vel[0]
        d.ctrl[:] = d.qpos[self.qadr]  # what holds before the first command lands
        derive_after_substeps(self.model, self.data)
        self.clip, self.frame = clip, 0
        # The robot starts on the clip: no turn.
        self.reference = Reference(clip, self.anchor, future_steps=self.observation.future_steps)
        self.action = np.zeros(len(self.policy.joint_names))
        if self.filter is not None:
            self.filter.reset(quat_matrices(d.qpos[3:7]), d.qpos[self.qadr], d.qpos[:2],
                              d.qvel[:3])
        self.observation.start(self._proprioception())
        obs = self._observation()
        if obs.shape[1] != self.obs_size:
            raise AmsError(f"{self.policy.path}: its observation layout has {self.obs_size} "
                           f"values, this robot's student observation {obs.shape[1]}")
        return obs

    def _proprioception(self) -> np.ndarray:
        d = self.data
        root = d.xmat[1].reshape(3, 3)
        return self.observation.proprioception(d.qpos[self.qadr], d.qvel[self.vadr], root,
                                               root.T @ d.cvel[1, :3], self.action)

    def _observation(self) -> np.ndarray:
        anchor_rot = self.data.xmat[self.anchor + 1].reshape(3, 3)
        return self.observation.vector(self.reference, self.frame, anchor_rot,
                                       self._estimate() if self.observation.base_state
                                       else None)

    def _estimate(self) -> Estimate:
        """The filter's estimate, or a perfect one: MuJoCo's anchor position and pelvis
        velocity (the velocity of the pelvis origin, as training observes it)."""
        if self.filter is not None:
            return self.filter.estimate()
        d = self.data
        return Estimate(anchor_pos=d.xpos[self.anchor + 1].copy(),
                        base_lin_vel_b=d.xmat[1].reshape(3, 3).T @ self._origin_velocity([0])[0])

    def _origin_velocity(self, bodies: list[int]) -> np.ndarray:
        """(B, 3) world velocity of each body's origin (cvel is about the tree's CoM)."""
        d = self.data
        ang = d.cvel[1:][bodies, :3]
        return d.cvel[1:][bodies, 3:] + np.cross(ang, d.xpos[1:][bodies] - d.subtree_com[1])

    def step(self, obs: np.ndarray) -> np.ndarray:
        """One control period: the policy's action → PD targets → physics → next obs."""
        nxt = min(self.frame + 1, self.clip.frames - 1)
        m, d = self.model, self.data
        action, targets = self.policy.act(obs, self.clip.joint_pos[nxt])
        if self.filter is None and not self.latency:
            d.ctrl[:] = targets
            mujoco.mj_step(m, d, self.decimation)
        else:  # the filter reads the IMU and encoders at every physics step, as on a robot
            for substep in range(self.decimation):
                if substep == self.latency:
                    d.ctrl[:] = targets
                mujoco.mj_step(m, d)
                if self.filter is not None:
                    quat, gyro, accel = simulated_imu(m, d)
                    self.filter.update(m.opt.timestep, quat_matrices(quat), gyro, accel,
                                       d.qpos[self.qadr], d.qvel[self.vadr],
                                       d.actuator_force)
        derive_after_substeps(self.model, self.data)
        self.frame, self.action = nxt, action
        self.observation.push(self._proprioception())
        return self._observation()

    # -- what evaluation records ----------------------------------------------------------
    def record(self) -> tuple[np.ndarray, ...]:
        d, c, f = self.data, self.clip, self.frame
        pos = d.xpos[1:][self.tracked].copy()
        ref = c.body_pos_w[f, self.tracked]
        force = np.linalg.norm(d.cfrc_ext[1:][self.feet, 3:], axis=-1)
        return (pos, ref, force > CONTACT_THRESHOLD_N, c.contacts[f],
                self._origin_velocity(self.feet),
                joint_overrun(d.qpos[self.qadr], self.robot.joint_limits))


def play_clip(player: Player, clip: Clip, split: str = "train") -> Rollout:
    """One rollout from frame 0 to the clip's end (the paper's rule decides success)."""
    obs = player.reset(clip)
    records = []
    for _ in range(clip.frames - 1):
        obs = player.step(obs)
        records.append(player.record())
    pos, ref, contacts, ref_contacts, foot_vel, overrun = (
        np.stack(x) for x in zip(*records, strict=True))
    return Rollout(name=clip.name, source=clip.source, split=split, body_pos=pos,
                   ref_body_pos=ref, contacts=contacts, ref_contacts=ref_contacts,
                   foot_vel=foot_vel, fps=clip.fps, joint_overrun=overrun)
