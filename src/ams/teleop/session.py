"""One teleoperation session: each camera frame becomes a G1 reference pose, and the student
policy tracks the reference stream in MuJoCo at its control rate.

Root signal: MediaPipe's world landmarks are centred on the hips, so the reference has no
horizontal travel; the student reads only the pelvis/torso orientation and the reference
root's own-frame velocities, so it follows the pose, the turn and the height in place.
The reference is turned to the robot's heading whenever a person (re)appears, and its
joints move at most ``max_joint_speed`` towards each new pose (no jumps when a person
appears or leaves). Nobody in the frame: the reference is the default standing pose. Legs
out of the frame: the legs hold the standing pose and the arms follow.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ams.deploy.layout import future_steps, observes_base_state
from ams.deploy.observation import quat_matrices, reference_terms, rotation_z, yaw_of
from ams.deploy.play import Player
from ams.deploy.policy_file import PolicyFile
from ams.errors import AmsError
from ams.motion.clip import Clip, clip_from_joints
from ams.retarget.stream import StreamRetargeter
from ams.robot import Robot
from ams.robot.floor import collision_geoms, lowest_z
from ams.robot.model import derive_after_substeps
from ams.teleop.estimator import Person, PoseEstimator
from ams.teleop.filter import OneEuroFilter

LEG_PREFIXES = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
                "right_ankle")


@dataclass
class TeleopConfig:
    max_joint_speed: float = 4.0  # rad/s the reference joints may move
    max_turn_speed: float = 3.0  # rad/s the reference root may turn
    max_root_speed: float = 1.0  # m/s the reference root may rise or sink
    min_cutoff_hz: float = 1.5  # 1€ filter on the landmarks
    beta: float = 2.0
    retarget_fps: float = 30.0  # the retargeter's nominal rate (its velocity limits)


@dataclass
class Records:
    frame_t: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    world: list[np.ndarray] = field(default_factory=list)  # (33, 3), nan when nobody
    image: list[np.ndarray] = field(default_factory=list)  # (33, 2)
    latency: list[dict[str, float]] = field(default_factory=list)
    ref_qpos: list[np.ndarray] = field(default_factory=list)  # per policy tick
    robot_qpos: list[np.ndarray] = field(default_factory=list)


def _angular_velocity(previous: np.ndarray, current: np.ndarray, dt: float) -> np.ndarray:
    """World angular velocity that turns ``previous`` into ``current`` over ``dt``."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(current @ previous.T).as_rotvec() / dt


def _turn_towards(quat: np.ndarray, target: np.ndarray, max_angle: float) -> np.ndarray:
    """wxyz ``quat`` turned towards ``target`` by at most ``max_angle`` radians."""
    from scipy.spatial.transform import Rotation

    now = Rotation.from_quat(np.r_[quat[1:], quat[0]])
    delta = (Rotation.from_quat(np.r_[target[1:], target[0]]) * now.inv()).as_rotvec()
    angle = float(np.linalg.norm(delta))
    if angle > max_angle:
        delta *= max_angle / angle
    xyzw = (Rotation.from_rotvec(delta) * now).as_quat()
    return np.r_[xyzw[3], xyzw[:3]]


def check_streamable(policy: PolicyFile) -> None:
    """Refuse, in one line, a policy that reads what a streamed reference cannot give: the
    clip's next frames, or a base state relative to the reference (no estimator, and the
    retargeted person has no place on the robot's floor)."""
    if future_steps(policy.layout) or observes_base_state(policy.layout):
        raise AmsError(f"{policy.path}: the policy observes the reference's next frames or "
                       "the base state; a streamed reference has neither (distil a student "
                       "without task.observations.student_future_steps and "
                       "student_base_state)")


class Teleop:
    def __init__(self, policy: PolicyFile, robot: Robot, estimator: PoseEstimator,
                 cfg: TeleopConfig | None = None):
        self.cfg = cfg or TeleopConfig()
        self.policy, self.robot, self.estimator = policy, robot, estimator
        self.player = Player(policy, robot)  # the MuJoCo robot, gains, decimation, checks
        check_streamable(policy)
        self.dt = policy.control_period_s
        self.filter = OneEuroFilter(self.cfg.min_cutoff_hz, self.cfg.beta)
        self.retargeter = StreamRetargeter(robot, fps=self.cfg.retarget_fps)
        self.fk = mujoco.MjData(robot.model)
        self.low_geoms = np.array(collision_geoms(robot.model))  # the floor rule's geoms
        self.anchor = robot.body_index(policy.anchor_body)
        self.standing = robot.model.key("default").qpos.copy()
        self.legs = np.array([any(n.startswith(p) for p in LEG_PREFIXES)
                              for n in robot.joint_names])
        self.records = Records()
        self.target = self.standing.copy()  # the newest pose asked for
        self.reference = self.standing.copy()  # what the policy tracks (speed-limited)
        self.turn = np.eye(3)
        self.person_seen = False
        self.clock = 0.0  # video time up to which the policy has run
        self._reset_robot()

    def _reset_robot(self) -> None:
        p = self.player
        m, d = p.model, p.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
        derive_after_substeps(m, d)
        p.action = np.zeros(len(self.policy.joint_names))
        p.observation.start(p._proprioception())
        self.previous = self._reference_frame(self.reference)

    # -- frames ---------------------------------------------------------------------------
    def on_frame(self, t: float, rgb: np.ndarray) -> str:
        """One camera frame; runs the policy up to the frame's time. Returns the status."""
        start = time.perf_counter()
        person = self.estimator.estimate(rgb, int(round(t * 1000)))
        return self.on_pose(t, person, time.perf_counter() - start, start)

    def on_pose(self, t: float, person: Person | None, pose_s: float, arrived: float) -> str:
        """A frame whose pose is estimated (``arrived``: perf_counter when the frame was
        there, so the latency counts estimation and any wait in between)."""
        start = arrived
        posed = time.perf_counter()
        status = self._retarget(person, t)
        retargeted = time.perf_counter()
        ticks = 0
        while self.clock + self.dt <= t + 1e-9 or (ticks == 0 and not self.records.ref_qpos):
            self._tick()
            self.clock += self.dt
            ticks += 1
        done = time.perf_counter()
        r = self.records
        r.frame_t.append(t)
        r.status.append(status)
        r.world.append(person.world if person else np.full((33, 3), np.nan))
        r.image.append(person.image if person else np.full((33, 2), np.nan))
        r.latency.append({"pose_ms": pose_s * 1e3, "wait_ms": (posed - start - pose_s) * 1e3,
                          "retarget_ms": (retargeted - posed) * 1e3,
                          "policy_ms": (done - retargeted) * 1e3,
                          "frame_to_action_ms": (done - start) * 1e3, "ticks": ticks})
        return status

    def _retarget(self, person: Person | None, t: float) -> str:
        if person is None:
            self.filter.reset()
            self.person_seen = False
            self.target = self.standing.copy()
            return "no person: holding the standing pose"
        q = self.retargeter.step(self.filter(person.world, t))
        if not self.person_seen:  # (re)appeared: face the robot's way
            self.turn = rotation_z(yaw_of(self.player.data.xmat[self.anchor + 1].reshape(3, 3))
                                   - yaw_of(quat_matrices(q[3:7])))
            self.person_seen = True
        q = q.copy()
        from scipy.spatial.transform import Rotation

        turned = self.turn @ quat_matrices(q[3:7])
        xyzw = Rotation.from_matrix(turned).as_quat()
        q[3:7] = np.r_[xyzw[3], xyzw[:3]]
        q[:2] = 0.0
        status = "tracking"
        if not person.legs_visible:
            joints = q[7:]
            joints[self.legs] = self.standing[7:][self.legs]
            q[2] = self.standing[2]
            status = "tracking the upper body: legs out of the frame hold the stance"
        self.target = q
        return status

    # -- the policy -----------------------------------------------------------------------
    def _reference_frame(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """FK of a reference pose, its root moved up or down so that its lowest collision
        geom rests on the floor (the retargeter puts a foot down; the speed limit and the
        held legs can change which part is lowest)."""
        self.fk.qpos[:] = q
        mujoco.mj_kinematics(self.robot.model, self.fk)
        g = self.low_geoms
        low = lowest_z(self.robot.model, g, self.fk.geom_xpos[g, 2], self.fk.geom_xmat[g, 8])
        q = q.copy()
        q[2] -= float(low.min())
        return {"q": q, "anchor": self.fk.xmat[self.anchor + 1].reshape(3, 3).copy(),
                "root": self.fk.xmat[1].reshape(3, 3).copy(), "pos": q[:3].copy()}

    def _tick(self) -> None:
        step = self.cfg.max_joint_speed * self.dt
        ref = self.reference.copy()
        ref[7:] += np.clip(self.target[7:] - ref[7:], -step, step)
        ref[2] += np.clip(self.target[2] - ref[2], -self.cfg.max_root_speed * self.dt,
                          self.cfg.max_root_speed * self.dt)
        ref[3:7] = _turn_towards(ref[3:7], self.target[3:7],
                                 self.cfg.max_turn_speed * self.dt)
        self.reference = ref
        frame = self._reference_frame(ref)
        ref = frame["q"]
        prev = self.previous
        lin = (frame["pos"] - prev["pos"]) / self.dt
        ang = _angular_velocity(prev["root"], frame["root"], self.dt)
        self.previous = frame
        p = self.player
        d = p.data
        terms = reference_terms(ref[7:], frame["anchor"], frame["root"], lin, ang,
                                d.xmat[self.anchor + 1].reshape(3, 3))
        action, d.ctrl[:] = self.policy.act(p.observation.with_terms(terms), ref[7:])
        mujoco.mj_step(p.model, d, p.decimation)
        derive_after_substeps(p.model, d)
        p.action = action
        p.observation.push(p._proprioception())
        self.records.ref_qpos.append(ref)
        self.records.robot_qpos.append(d.qpos.copy())

    # -- results --------------------------------------------------------------------------
    def reference_clip(self, name: str = "teleop") -> Clip:
        """The reference the policy tracked, one frame per policy tick (a valid clip)."""
        q = np.stack(self.records.ref_qpos)
        return clip_from_joints(self.robot, name=name, fps=1.0 / self.dt, root_pos=q[:, :3],
                                root_quat=q[:, 3:7], joint_pos=q[:, 7:])
