"""The ground wrench a trajectory needs, from MuJoCo's inverse dynamics, and where its
centre of pressure falls relative to the soles on the floor.

A reference is physically performable only if the floor can supply what it asks for:
inverse dynamics of the trajectory with contacts and constraints off leaves the whole
external wrench on the free joint. The floor can push only upwards (f_z > 0), only inside
the friction cone, and only through the soles in contact, so the wrench's centre of
pressure (CoP) must lie in the hull of those soles. The model is the simulator's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ams.robot.kinematics import Kinematics, forward_kinematics, qpos_batch
from ams.robot.model import Robot
from ams.robot.support import support_distance

GRAVITY = 9.81  # m/s², the scene's (MuJoCo's default)
AIRBORNE_FORCE_SHARE = 0.05  # the floor carries less than 5 % of the weight: in flight
EXCURSION_LEVELS_M = (0.02, 0.05, 0.10)


@dataclass
class GroundWrench:
    """Per frame, the wrench the floor must apply (world frame)."""

    force: np.ndarray  # (T, 3) N
    cop: np.ndarray  # (T, 2) m, centre of pressure on the floor (NaN in flight)
    airborne: np.ndarray  # (T,) bool: the trajectory needs (almost) no ground force

    @property
    def friction_ratio(self) -> np.ndarray:
        """|f_xy| / f_z: the friction coefficient the frame needs (inf in flight)."""
        fz = np.where(self.airborne, np.nan, self.force[:, 2])
        return np.linalg.norm(self.force[:, :2], axis=1) / fz


def tangent_derivatives(robot: Robot, qpos: np.ndarray, fps: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations (T, nv) by central differences on the configuration
    manifold; the first and last frame copy their neighbour's acceleration."""
    model = robot.model
    frames = len(qpos)
    dt = 1.0 / fps
    step = np.zeros((max(frames - 1, 0), model.nv))
    for t in range(frames - 1):
        mujoco.mj_differentiatePos(model, step[t], dt, qpos[t], qpos[t + 1])
    qvel = np.zeros((frames, model.nv))
    if frames > 1:
        qvel[1:-1] = 0.5 * (step[1:] + step[:-1])
        qvel[0], qvel[-1] = step[0], step[-1]
    qacc = np.zeros((frames, model.nv))
    if frames > 2:
        qacc[1:-1] = (step[1:] - step[:-1]) * fps
        qacc[0], qacc[-1] = qacc[1], qacc[-2]
    return qvel, qacc


def ground_wrench(robot: Robot, qpos: np.ndarray, fps: float,
                  qvel: np.ndarray | None = None, qacc: np.ndarray | None = None
                  ) -> GroundWrench:
    """The external wrench on the root that the motion needs, as a floor force and CoP."""
    model = _free_model(robot)
    data = mujoco.MjData(model)
    if qvel is None or qacc is None:
        qvel, qacc = tangent_derivatives(robot, qpos, fps)
    frames = len(qpos)
    force = np.zeros((frames, 3))
    torque = np.zeros((frames, 3))
    rot = np.zeros(9)
    for t in range(frames):
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos[t], qvel[t], qacc[t]
        mujoco.mj_inverse(model, data)
        mujoco.mju_quat2Mat(rot, qpos[t, 3:7])
        force[t] = data.qfrc_inverse[0:3]  # world-frame force at the root origin
        torque[t] = rot.reshape(3, 3) @ data.qfrc_inverse[3:6]  # local → world, root origin
    airborne = force[:, 2] < AIRBORNE_FORCE_SHARE * robot.mass_kg * GRAVITY
    root = qpos[:, 0:3]
    fz = np.where(airborne, np.nan, force[:, 2])
    # Moment about the floor point s vanishes horizontally: s = p + (…)/f_z.
    cop = np.stack([root[:, 0] - (torque[:, 1] + root[:, 2] * force[:, 0]) / fz,
                    root[:, 1] + (torque[:, 0] - root[:, 2] * force[:, 1]) / fz], axis=1)
    return GroundWrench(force, cop, airborne)


_FREE: dict[int, mujoco.MjModel] = {}


def _free_model(robot: Robot) -> mujoco.MjModel:
    """The robot's model with contacts and every other constraint off."""
    key = id(robot.model)
    if key not in _FREE:
        model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        _FREE[key] = model
    return _FREE[key]


@dataclass
class DynamicReport:
    """What the floor would have to do for one clip, and how often it cannot."""

    excursion_m: np.ndarray  # (T,) CoP distance outside the support soles (NaN in flight)
    airborne: np.ndarray  # (T,) bool
    friction_ratio: np.ndarray  # (T,)
    fps: float

    def share_beyond(self, level_m: float) -> float:
        """Share of all frames whose CoP is more than ``level_m`` outside the soles."""
        return float(np.mean(np.nan_to_num(self.excursion_m, nan=0.0) > level_m))

    @property
    def longest_airborne_s(self) -> float:
        return longest_run(self.airborne) / self.fps

    @property
    def unsupported(self) -> np.ndarray:
        """(T,) bool: frames that need a ground force while no foot is labelled down — a
        jump whose flight is not a free fall, which no policy can follow as written."""
        return np.isposinf(self.excursion_m)

    @property
    def longest_unsupported_s(self) -> float:
        return longest_run(self.unsupported) / self.fps

    def summary(self) -> dict:
        out = {f"cop_beyond_{round(level * 100)}cm": round(self.share_beyond(level), 4)
               for level in EXCURSION_LEVELS_M}
        ratio = self.friction_ratio[np.isfinite(self.friction_ratio)]
        out["longest_airborne_s"] = round(self.longest_airborne_s, 3)
        out["longest_unsupported_s"] = round(self.longest_unsupported_s, 3)
        out["max_friction_ratio"] = round(float(ratio.max()), 3) if ratio.size else 0.0
        out["max_excursion_m"] = round(float(np.nanmax(self.excursion_m, initial=0.0)), 4)
        return out


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest stretch of True."""
    best = run = 0
    for value in mask:
        run = run + 1 if value else 0
        best = max(best, run)
    return best


def dynamic_report(robot: Robot, root_pos: np.ndarray, root_quat: np.ndarray,
                   joint_pos: np.ndarray, contacts: np.ndarray, fps: float) -> DynamicReport:
    """Required-CoP excursion of a trajectory against the soles its contact labels put down."""
    qpos = qpos_batch(robot, root_pos, root_quat, joint_pos)
    wrench = ground_wrench(robot, qpos, fps)
    feet_pos, feet_mat = foot_poses(robot, forward_kinematics(robot, root_pos, root_quat,
                                                              joint_pos))
    excursion = support_distance(robot, np.nan_to_num(wrench.cop), feet_pos, feet_mat,
                                 contacts)
    excursion = np.where(wrench.airborne, np.nan, excursion)
    # A frame that needs ground force with no foot labelled down is as bad as it gets.
    excursion = np.where(_unsupported(wrench, contacts), np.inf, excursion)
    return DynamicReport(excursion, wrench.airborne, wrench.friction_ratio, fps)


def unsupported_frames(robot: Robot, qpos: np.ndarray, contacts: np.ndarray,
                       fps: float) -> np.ndarray:
    """(T,) bool: frames of ``qpos`` (T, nq) whose inverse dynamics needs ground force
    with no foot labelled down (``DynamicReport.unsupported`` without the CoP pass)."""
    return _unsupported(ground_wrench(robot, qpos, fps), contacts)


def _unsupported(wrench: GroundWrench, contacts: np.ndarray) -> np.ndarray:
    return ~wrench.airborne & ~np.asarray(contacts, dtype=bool).any(axis=1)


def foot_poses(robot: Robot, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    """Foot body positions (T, 2, 3) and rotation matrices (T, 2, 3, 3) of a forward
    kinematics pass (ams.robot.kinematics) that a caller has anyway."""
    feet = [robot.body_index(b) for b in robot.foot_bodies]
    quat = kin.body_quat[:, feet]  # wxyz
    mat = Rotation.from_quat(quat[..., [1, 2, 3, 0]].reshape(-1, 4)).as_matrix()
    return kin.body_pos[:, feet].copy(), mat.reshape(len(quat), 2, 3, 3)
