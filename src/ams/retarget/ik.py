"""Per-frame, warm-started inverse kinematics on the G1 with mink.

One ``FrameIK`` holds a mink configuration; each ``solve`` starts from the previous frame's
answer, so a clip costs a couple of QP iterations per frame and a landmark stream can call
it one frame at a time. Joint-position and joint-velocity limits are QP constraints.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from ams.retarget.targets import FEET, K, RobotSkeleton, Targets
from ams.robot import Robot
from ams.robot.g1 import soft_limits

# (frame type, frame name, keypoint or None, position cost, orientation cost)
TASKS: tuple[tuple[str, str, str | None, float, float], ...] = (
    ("body", "pelvis", None, 2.0, 2.0),
    ("body", "torso_link", None, 0.0, 1.0),
    ("site", "ams_head", "head", 0.5, 0.0),
    ("body", "left_hip_roll_link", "left_hip", 0.5, 0.0),
    ("body", "right_hip_roll_link", "right_hip", 0.5, 0.0),
    ("body", "left_knee_link", "left_knee", 1.0, 0.0),
    ("body", "right_knee_link", "right_knee", 1.0, 0.0),
    ("site", "left_foot", None, 8.0, 2.0),
    ("site", "right_foot", None, 8.0, 2.0),
    ("body", "left_elbow_link", "left_elbow", 1.0, 0.0),
    ("body", "right_elbow_link", "right_elbow", 1.0, 0.0),
    ("site", "ams_left_wrist", "left_wrist", 3.0, 0.0),
    ("site", "ams_right_wrist", "right_wrist", 3.0, 0.0),
)
END_EFFECTORS = ("left_wrist", "right_wrist")  # plus the two sole sites
POSTURE_COST = 0.02
WRIST_BODIES = ("wrist_roll_rubber_hand", "wrist_roll_link")  # 23-DoF, 29-DoF
COLD_ITERATIONS = 30
# Upper-arm twist is nearly free for the hand targets; without a pull to rest it wanders to
# a twisted branch when the collision constraint blocks the direct path.
TWIST_COST = 0.1
# Geom groups kept apart by a collision-avoidance constraint (arms vs trunk, leg vs leg).
_ARM = ("{s}_hand_collision", "{s}_elbow_yaw_collision")
_TRUNK = ("pelvis_collision", "torso_collision", "{s}_hip_collision", "{s}_thigh_collision")
_LEG = ("{s}_thigh_collision", "{s}_shin_collision", "{s}_linkage_brace_collision")


def _posture_costs(model: mujoco.MjModel) -> np.ndarray:
    cost = np.full(model.nv, POSTURE_COST)
    cost[:6] = 0.0  # the floating base follows the pelvis target only
    for j in range(model.njnt):
        if model.joint(j).name.endswith("shoulder_yaw_joint"):
            cost[model.jnt_dofadr[j]] = TWIST_COST
    return cost


def _collision_pairs() -> list[tuple[list[str], list[str]]]:
    pairs = []
    for side in ("left", "right"):
        pairs.append(([g.format(s=side) for g in _ARM], [g.format(s=side) for g in _TRUNK]))
    pairs.append(([g.format(s="left") for g in _LEG], [g.format(s="right") for g in _LEG]))
    return pairs
DAMPING = 1e-3


@functools.lru_cache(maxsize=4)
def _ik_model(robot_name: str, mjcf: str) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(mjcf)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[3] = 1.0
    mujoco.mj_kinematics(model, data)
    torso = model.body("torso_link").id
    world_to_torso = data.xmat[torso].reshape(3, 3).T
    chest = 0.5 * (data.xpos[model.body("left_shoulder_roll_link").id]
                   + data.xpos[model.body("right_shoulder_roll_link").id])
    head = data.geom_xpos[model.geom("head_collision").id]
    body = spec.body("torso_link")
    for name, point in (("ams_chest", chest), ("ams_head", head)):
        body.add_site(name=name, pos=world_to_torso @ (point - data.xpos[torso]))
    for side in ("left", "right"):  # the wrist-roll joint's body, on either variant
        wrist = next(f"{side}_{n}" for n in WRIST_BODIES
                     if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{side}_{n}") >= 0)
        spec.body(wrist).add_site(name=f"ams_{side}_wrist", pos=[0.0, 0.0, 0.0])
    ik = spec.compile()
    # The IK keeps every joint inside the soft range the tracking task does not penalise.
    hinge = ik.jnt_limited.astype(bool) & (ik.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    ik.jnt_range[hinge] = soft_limits(ik.jnt_range[hinge])
    return ik


def ik_model(robot: Robot) -> mujoco.MjModel:
    """The robot's scene plus chest, head and wrist sites (same qpos layout)."""
    return _ik_model(robot.name, str(robot.mjcf_path))


@dataclass
class FrameTargets:
    """One frame of targets: keypoints (K, 3), pelvis pose, torso (3, 3), soles (2, 3, ...)."""

    points: np.ndarray
    pelvis_pos: np.ndarray
    pelvis_rot: np.ndarray
    torso_rot: np.ndarray
    foot_pos: np.ndarray
    foot_rot: np.ndarray

    @classmethod
    def at(cls, targets: Targets, t: int) -> FrameTargets:
        return cls(targets.points[t], targets.pelvis_pos[t], targets.pelvis_rot[t],
                   targets.torso_rot[t],
                   targets.foot_pos[t], targets.foot_rot[t])


def _se3(rot: np.ndarray, pos: np.ndarray) -> mink.SE3:
    return mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rot), pos)


class FrameIK:
    """Warm-started per-frame IK: call ``solve`` once per frame, in order."""

    def __init__(self, robot: Robot, iterations: int = 2, warm_start: bool = True,
                 solver: str = "daqp") -> None:
        self.robot = robot
        self.model = ik_model(robot)
        self.skeleton = RobotSkeleton.from_model(self.model)
        self.iterations = iterations
        self.warm_start = warm_start
        self.solver = solver
        self.config = mink.Configuration(self.model)
        self.tasks = [mink.FrameTask(name, kind, pos, ori, lm_damping=1.0)
                      for kind, name, _, pos, ori in TASKS]
        self.posture = mink.PostureTask(self.model, cost=_posture_costs(self.model))
        velocities = {n: float(v) for n, v in zip(robot.joint_names, robot.velocity_limit,
                                                    strict=True)}
        self.position_limit = [mink.ConfigurationLimit(self.model)]
        collisions = mink.CollisionAvoidanceLimit(
            self.model, _collision_pairs(), minimum_distance_from_collisions=-0.01,
            collision_detection_distance=0.05)
        self.cold_limits = [*self.position_limit, collisions]
        self.limits = [*self.cold_limits, mink.VelocityLimit(self.model, velocities)]
        self.home = self.model.qpos0.copy()
        self.home[:3] = robot.default_root_pos
        self.home[3:7] = [1.0, 0.0, 0.0, 0.0]
        self.home[robot.qpos_adr] = robot.default_joint_pos
        self.posture.set_target(self.home)
        self.started = False

    def reset(self) -> None:
        """Forget the warm start (the next frame converges from the default pose)."""
        self.started = False

    def _set_targets(self, frame: FrameTargets) -> None:
        for (_, name, key, _, _), task in zip(TASKS, self.tasks, strict=True):
            if name == "pelvis":
                task.set_target(_se3(frame.pelvis_rot, frame.pelvis_pos))
            elif name == "torso_link":
                task.set_target(_se3(frame.torso_rot, frame.points[K["chest"]]))
            elif name in ("left_foot", "right_foot"):
                f = FEET.index(name.split("_")[0])
                task.set_target(_se3(frame.foot_rot[f], frame.foot_pos[f]))
            elif key is not None:
                task.set_target(_se3(np.eye(3), frame.points[K[key]]))

    def solve(self, frame: FrameTargets, dt: float) -> np.ndarray:
        """qpos (nq,) for this frame; joint speeds stay within the actuator limits."""
        self._set_targets(frame)
        tasks = [*self.tasks, self.posture]
        if not (self.started and self.warm_start):
            # Cold start: from the (collision-free) default pose on the pelvis target, in
            # small speed-limited steps so the legs cannot jump to an equivalent flipped
            # branch (hip roll and yaw near ±π).
            q = self.home.copy()
            q[:3] = frame.pelvis_pos
            q[3:7] = mink.SO3.from_matrix(frame.pelvis_rot).wxyz
            self.config.update(q)
            for _ in range(COLD_ITERATIONS):
                v = mink.solve_ik(self.config, tasks, dt, self.solver, DAMPING,
                                  limits=self.limits)
                self.config.integrate_inplace(v, dt)
            self.started = True
            return self.config.q.copy()
        step = dt / self.iterations  # speed limits then bound the whole frame's motion
        for _ in range(self.iterations):
            v = mink.solve_ik(self.config, tasks, step, self.solver, DAMPING,
                              limits=self.limits)
            self.config.integrate_inplace(v, step)
        return self.config.q.copy()


def solve_clip(ik: FrameIK, targets: Targets, fps: float) -> np.ndarray:
    """qpos (T, nq) for every frame of ``targets``, warm-started frame to frame."""
    ik.reset()
    return np.stack([ik.solve(FrameTargets.at(targets, t), 1.0 / fps)
                     for t in range(targets.frames)])
