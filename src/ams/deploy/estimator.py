"""The base state a real G1 does not measure: a kinematic-inertial Kalman filter.

A base-state student (``task.observations.student_base_state``) observes the anchor body's
world position and the pelvis's linear velocity. ``LowState_`` carries neither, only the
IMU (orientation, gyroscope, accelerometer) and the joint encoders. This filter is the
linear one of the legged-robot literature (Bloesch et al. 2013's kinematic-inertial idea
in the linear form of MIT Cheetah's estimator): the state is the pelvis position and
velocity and both feet's positions in the world; the accelerometer predicts, and each foot
on the ground gives three measurements through the leg's forward kinematics: where the foot
is relative to the pelvis, that it does not move (so the pelvis moves against the leg), and
that it sits at floor height. A foot in the air only follows the kinematics.

Which foot stands, and how far to trust it, comes from the legs' joint torques (the motors'
``tau_est``): a quasi-static force balance through each leg's Jacobian gives the ground's
push on the foot. A foot stands when it carries most of the body weight
(``min_stance_share``), or part of it while it moves slower than ``stance_speed_gate``
against the predicted pelvis velocity (both feet down). A foot that touches down, lifts
off or rolls moves while it touches the floor: trusted then, it dragged the estimate by
10-20 cm over a 3-s MoCap clip (measured on ams play rollouts). Orientation is the IMU's;
yaw drift is not this filter's business (the reference is read relative to the robot's
heading).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ams.deploy.observation import Estimate
from ams.robot import Robot

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise densities (standard deviations; process ones per √s) of the filter."""

    accel_noise: float = 0.5  # m/s² per √s: the accelerometer, its offset from the pelvis
    position_noise: float = 0.01  # m per √s: the pelvis position's own process noise
    stance_foot_noise: float = 0.01  # m per √s: a standing foot may creep (slip, rolling)
    swing_foot_noise: float = 10.0  # m per √s: a foot in the air goes where its leg takes it
    kinematic_noise: float = 0.01  # m: foot position from encoders and link lengths
    velocity_noise: float = 0.1  # m/s: a standing foot's velocity through the leg's Jacobian
    height_noise: float = 0.01  # m: a standing foot at floor height
    min_stance_share: float = 0.8  # of the body weight on a foot before it counts as standing
    # ... or at least min_support_share of it while the foot moves slower than this against
    # the predicted pelvis velocity (both feet down, each carrying part of the weight)
    stance_speed_gate: float | None = 0.1  # m/s
    min_support_share: float = 0.25


def simulated_imu(model: mujoco.MjModel, data: mujoco.MjData
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the G1's pelvis IMU reports in MuJoCo: orientation (w, x, y, z), angular
    velocity and specific force (gravity in), both in the pelvis frame. The acceleration is
    that of the last constraint solve (mj_step computes it: the model has an accelerometer)."""
    acc = np.zeros(6)
    mujoco.mj_objectAcceleration(model, data, mujoco.mjtObj.mjOBJ_BODY, 1, acc, 1)
    return data.qpos[3:7].copy(), data.qvel[3:6].copy(), acc[3:].copy()


class BaseEstimator:
    """Pelvis position and velocity from the IMU, the encoders and the feet's contacts."""

    def __init__(self, robot: Robot, anchor_body: str, cfg: EstimatorConfig | None = None):
        self.robot, self.cfg = robot, cfg or EstimatorConfig()
        self.model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))  # kinematics only
        self.data = mujoco.MjData(self.model)
        self.feet = [robot.body_index(b) + 1 for b in robot.foot_bodies]  # MuJoCo body ids
        self.anchor = robot.body_index(anchor_body) + 1
        self.jacp = np.zeros((3, self.model.nv))
        self.jacr = np.zeros((3, self.model.nv))
        self.vadr = self.model.jnt_dofadr[self.model.actuator_trnid[:, 0]]
        self.legs = [self._leg_joints(foot) for foot in self.feet]  # indices into the joints
        self.weight = robot.mass_kg * -GRAVITY[2]
        self.foot_height = self._standing_foot_height()
        self.x = np.zeros(12)  # pelvis position, velocity, left foot, right foot (world)
        self.P = np.eye(12)
        self.rot = np.eye(3)
        self.anchor_rel = np.zeros(3)  # anchor minus pelvis, world axes

    def _standing_foot_height(self) -> float:
        """Height of a foot body's origin over the lowest point of its collision geoms, in
        the default keyframe (feet flat): where that origin sits when the sole is down."""
        from ams.robot.floor import collision_geoms, lowest_z

        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
        mujoco.mj_kinematics(m, d)
        heights = []
        for body in self.feet:
            geoms = np.array([g for g in collision_geoms(m) if m.geom_bodyid[g] == body])
            low = lowest_z(m, geoms, d.geom_xpos[geoms, 2], d.geom_xmat[geoms, 8])
            heights.append(d.xpos[body, 2] - low.min())
        return float(np.mean(heights))

    def _leg_joints(self, foot: int) -> np.ndarray:
        """The actuated joints between the pelvis and ``foot`` (a MuJoCo body id)."""
        m, chain, body = self.model, set(), foot
        while body > 1:
            chain.add(body)
            body = int(m.body_parentid[body])
        return np.array([j for j, dof in enumerate(self.vadr)
                         if int(m.dof_bodyid[dof]) in chain])

    def _legs(self, rot: np.ndarray, joint_pos: np.ndarray, gyro: np.ndarray,
              joint_vel: np.ndarray, torque: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each foot relative to the pelvis (world axes), its velocity relative to the
        pelvis's origin, (2, 3) each, and the ground's vertical push on it (2,) from the
        leg's joint torques (τ = −Jᵀ F, the leg's own weight and inertia left out):
        forward kinematics with the pelvis at the origin."""
        m, d = self.model, self.data
        d.qpos[:3] = 0.0
        mujoco.mju_mat2Quat(d.qpos[3:7], rot.reshape(-1))
        d.qpos[self.robot.qpos_adr] = joint_pos
        d.qvel[:] = 0.0
        d.qvel[3:6] = gyro  # the free joint's angular velocity is in the pelvis frame
        d.qvel[self.vadr] = joint_vel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        rel, vel, push = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2)
        for i, body in enumerate(self.feet):
            rel[i] = d.xpos[body]
            mujoco.mj_jac(m, d, self.jacp, self.jacr, d.xpos[body], body)
            vel[i] = self.jacp @ d.qvel
            if torque is not None:
                leg = self.legs[i]
                jac = np.vstack([self.jacp, self.jacr])[:, self.vadr[leg]]  # (6, 6)
                wrench = -np.linalg.lstsq(jac.T, torque[leg], rcond=None)[0]
                push[i] = wrench[2]
        self.anchor_rel = d.xpos[self.anchor].copy()
        return rel, vel, push

    def reset(self, pelvis_rot: np.ndarray, joint_pos: np.ndarray, pelvis_xy: np.ndarray,
              pelvis_vel: np.ndarray | None = None) -> None:
        """Start with the pelvis above ``pelvis_xy``, the lower foot on the floor, and the
        pelvis's world velocity ``pelvis_vel`` (a robot starts at rest: zero)."""
        rel, _, _ = self._legs(pelvis_rot, joint_pos, np.zeros(3), np.zeros_like(joint_pos))
        z = self.foot_height - float(rel[:, 2].min())
        pelvis = np.array([pelvis_xy[0], pelvis_xy[1], z])
        vel = np.zeros(3) if pelvis_vel is None else np.asarray(pelvis_vel, float)
        self.x = np.concatenate([pelvis, vel, pelvis + rel[0], pelvis + rel[1]])
        self.P = np.diag([1e-4] * 3 + [1e-2] * 3 + [1e-4] * 6)
        self.rot = pelvis_rot.copy()

    def update(self, dt: float, pelvis_rot: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
               joint_pos: np.ndarray, joint_vel: np.ndarray, torque: np.ndarray) -> None:
        """One state ``dt`` seconds after the last: the IMU (pelvis frame) and the motors'
        positions, velocities and torques, in the robot's joint order."""
        c, x = self.cfg, self.x
        self.rot = pelvis_rot
        rel, vel, push = self._legs(pelvis_rot, joint_pos, gyro, joint_vel, torque)
        share = np.clip(push / self.weight, 0.0, 1.0)
        standing = share >= c.min_stance_share
        if c.stance_speed_gate is not None:
            still = np.linalg.norm(x[3:6] + vel, axis=1) < c.stance_speed_gate
            standing |= still & (share >= c.min_support_share)
        # Predict: the accelerometer's specific force turned to the world, plus gravity.
        a = pelvis_rot @ accel + GRAVITY
        F = np.eye(12)
        F[0:3, 3:6] = dt * np.eye(3)
        x = F @ x
        x[0:3] += 0.5 * dt * dt * a
        x[3:6] += dt * a
        feet_q = [c.stance_foot_noise if s else c.swing_foot_noise for s in standing]
        q = np.r_[[c.position_noise] * 3, [c.accel_noise] * 3,
                  [feet_q[0]] * 3, [feet_q[1]] * 3] ** 2 * dt
        P = F @ self.P @ F.T + np.diag(q)
        # Measure: foot minus pelvis = the leg (both feet); a standing foot also holds still
        # (the pelvis moves against its leg) and sits at floor height.
        rows, values, noise = [], [], []
        for i in range(2):
            foot = slice(6 + 3 * i, 9 + 3 * i)
            h = np.zeros((3, 12))
            h[:, foot] = np.eye(3)
            h[:, 0:3] = -np.eye(3)
            rows.append(h)
            values.append(rel[i])
            noise += [c.kinematic_noise if standing[i] else 10 * c.kinematic_noise] * 3
            if standing[i]:
                h = np.zeros((3, 12))
                h[:, 3:6] = np.eye(3)
                rows.append(h)
                values.append(-vel[i])
                noise += [c.velocity_noise] * 3
                h = np.zeros((1, 12))
                h[0, foot.start + 2] = 1.0
                rows.append(h)
                values.append(np.array([self.foot_height]))
                noise.append(c.height_noise)
        H, y = np.vstack(rows), np.concatenate(values)
        S = H @ P @ H.T + np.diag(np.square(noise))
        K = np.linalg.solve(S, H @ P).T
        self.x = x + K @ (y - H @ x)
        self.P = (np.eye(12) - K @ H) @ P
        self.P = 0.5 * (self.P + self.P.T)

    def estimate(self) -> Estimate:
        """The anchor's world position and the pelvis's velocity in the pelvis frame."""
        return Estimate(anchor_pos=self.x[0:3] + self.anchor_rel,
                        base_lin_vel_b=self.rot.T @ self.x[3:6])
