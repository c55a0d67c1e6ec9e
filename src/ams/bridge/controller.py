"""`ams deploy`: the controller for the real G1 and for `ams robot sim` alike.

State machine: zero torque → damping → move to the start pose (interpolated) → hold →
policy at the control rate → damping when stopped, at the clip's end or on any fault.
A policy that observes the base state gets it from a kinematic-inertial filter
(ams.deploy.estimator) run on every valid state from the policy's first tick on.
Safety, checked on every tick while the motors hold a pose or run the policy: a stale
state (watchdog), the pelvis tilted past a limit, a joint beyond its range, a torque beyond
the motor's limit; each drops to damping and stays there. The policy's targets are bounded
where the motor saturates at the joint range's edge; every message carries its CRC; a
state with a wrong CRC is dropped and counted.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from ams.bridge import protocol
from ams.deploy.estimator import BaseEstimator
from ams.deploy.layout import observes_base_state
from ams.deploy.observation import (
    Reference,
    StudentObservation,
    quat_matrices,
    rotation_z,
    yaw_of,
)
from ams.deploy.policy_file import PolicyFile, check_robot
from ams.errors import AmsError
from ams.motion.clip import Clip
from ams.robot import Robot
from ams.robot.g1 import JOINT_GUARD_MARGIN_RAD


class Phase(enum.Enum):
    ZERO_TORQUE = "zero_torque"
    DAMPING = "damping"
    MOVE = "move"
    HOLD = "hold"
    POLICY = "policy"
    DONE = "done"


@dataclass
class DeployConfig:
    domain: int = protocol.DEFAULT_DOMAIN
    interface: str = "lo"
    motor_map: str = protocol.DEFAULT_MOTOR_MAP
    auto_start: bool = False  # advance by the times below instead of by keys
    damping_s: float = 0.5  # auto start: damping before the move
    move_s: float = 2.0  # interpolation to the start pose
    hold_s: float = 1.0  # auto start: at the start pose before the policy
    end_s: float = 0.5  # damping after the clip's end (or, auto start, a fault), then done
    watchdog_s: float = 0.1  # newest valid state older than this: damping
    max_tilt_rad: float = 1.0  # pelvis z axis from the vertical
    joint_margin_rad: float = JOINT_GUARD_MARGIN_RAD  # beyond the hard joint limits
    torque_factor: float = 1.2  # of each motor's effort limit
    damping_kd: float = 2.0  # N·m·s/rad in damping
    # Move and hold with stiffer PD (kp × this, kd × its root: the same damping ratio): at
    # the policy's gains the pose sags under gravity (measured on a synthetic clip's first
    # pose: the pelvis 2.4 cm low, a shoulder 0.45 rad off), a start no training episode
    # began from; at 3× 0.7 cm and 0.07 rad, within the training's start noise, at 41 % of
    # the motors' torque limits.
    hold_stiffness: float = 3.0
    # The arms swing out sideways by this shoulder roll at the move's midpoint: straight in
    # joint space from the hanging pose, an arm bound for a pose behind the hip (a synthetic
    # clip's first pose) caught its hand on the hip as it lagged its targets, and stayed
    # 0.37 rad short of the pose into the policy's start.
    arm_swing_rad: float = 0.3
    wait_state_s: float = 10.0  # no state at all for this long: give up
    log: Path | None = None

    @property
    def auto_start_s(self) -> float:
        """Seconds from the first state to the policy's first tick under the auto start."""
        return self.damping_s + self.move_s + self.hold_s


@dataclass
class Measured:
    """A valid LowState_ in the policy's joint order."""

    time: float
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    torque: np.ndarray
    pelvis_rot: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray  # the IMU's specific force, pelvis frame


@dataclass
class Events:
    """What happened, for the summary and the tests."""

    transitions: list[tuple[float, str, str]] = field(default_factory=list)  # time, phase, why
    policy_ticks: list[tuple[float, int]] = field(default_factory=list)  # state time, frame
    crc_dropped: int = 0
    states: int = 0
    filtered: int = 0  # states the base-state filter took
    commands: int = 0
    fault: str | None = None
    yaw: float = 0.0


class Controller:
    """The state machine, free of I/O: ``tick`` turns the newest state into a command."""

    def __init__(self, policy: PolicyFile, robot: Robot, clip: Clip | None, cfg: DeployConfig):
        if policy.kind != "student":
            raise AmsError(f"{policy.path}: a {policy.kind} policy needs privileged state; "
                           "deploy an exported student")
        check_robot(policy, robot.name, robot.joint_names, robot.body_names)
        if clip is not None and abs(clip.fps * policy.control_period_s - 1.0) > 1e-6:
            raise AmsError(f"{clip.name}: {clip.fps:g} fps, the policy runs at "
                           f"{1 / policy.control_period_s:g} Hz")
        self.policy, self.robot, self.clip, self.cfg = policy, robot, clip, cfg
        self.slots = protocol.motor_indices(policy.joint_names, cfg.motor_map)
        self.low, self.high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
        self.effort = robot.effort_limit
        pose = clip.joint_pos[0] if clip is not None else policy.default_joint_pos
        self.start_pose = np.clip(pose, self.low, self.high)
        # The policy's PD targets as trained, which reach past the joint range (an ankle
        # held at its limit is pushed by a target beyond it: ~1 % of a trained student's
        # joint-steps, up to 2.3 rad past), bounded where the motor saturates at the
        # range's edge: a target further out adds no torque there. Clipped to the range
        # itself, the stance ankle lost its torque in deep squats, and a student that
        # tracks 100 % from the bridge's start (lockstep, `ams play --start bridge`)
        # tracked 33 %.
        reach = self.effort / np.maximum(policy.kp, 1e-9)
        self.target_low, self.target_high = self.low - reach, self.high + reach
        self.model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))  # kinematics only
        self.data = mujoco.MjData(self.model)
        self.anchor = robot.body_index(policy.anchor_body)
        self.observation = StudentObservation(policy)
        self.events = Events()
        self.phase = Phase.ZERO_TORQUE
        self.since = 0.0  # time the phase began
        self.move_from = self.start_pose
        outward = {"left_shoulder_roll_joint": 1.0, "right_shoulder_roll_joint": -1.0}
        arms = [n for n in outward if n in policy.joint_names]
        self.shoulder_roll = [policy.joint_names.index(n) for n in arms]
        self.outward = np.array([outward[n] for n in arms])
        self.frame = 0
        self.action = np.zeros(len(policy.joint_names))
        self.reference: Reference | None = None
        self.mode_machine = 0  # the robot's, from its states
        self.estimator = BaseEstimator(robot, policy.anchor_body) \
            if observes_base_state(policy.layout) else None
        self.filtered_at: float | None = None  # time of the last state the filter took

    # -- transitions ----------------------------------------------------------------------
    def enter(self, phase: Phase, now: float, why: str = "") -> None:
        self.phase, self.since = phase, now
        self.events.transitions.append((now, phase.value, why))

    def request(self, key: str, now: float, state: Measured | None) -> None:
        """Keyboard: s starts (move to the pose), p runs the policy from the pose, d damps,
        q damps and ends."""
        if key == "s" and self.phase in (Phase.ZERO_TORQUE, Phase.DAMPING) \
                and self.events.fault is None and state is not None:
            self.move_from = state.joint_pos.copy()
            self.enter(Phase.MOVE, now, "key s")
        elif key == "p" and self.phase == Phase.HOLD and self.clip is not None:
            self.enter(Phase.POLICY, now, "key p")
        elif key == "d" and self.phase != Phase.DONE:
            self.enter(Phase.DAMPING, now, "key d")
        elif key == "q":
            self.enter(Phase.DONE, now, "key q")

    def _safety(self, now: float, state: Measured | None) -> str | None:
        if state is None or now - state.time > self.cfg.watchdog_s:
            age = "none" if state is None else f"{(now - state.time) * 1000:.0f} ms old"
            return f"stale state ({age})"
        tilt = float(np.arccos(np.clip(state.pelvis_rot[2, 2], -1.0, 1.0)))
        if tilt > self.cfg.max_tilt_rad:
            return f"tilt {tilt:.2f} rad"
        m = self.cfg.joint_margin_rad
        out = np.flatnonzero((state.joint_pos < self.low - m) | (state.joint_pos > self.high + m))
        if len(out):
            return f"joint {self.policy.joint_names[out[0]]} at {state.joint_pos[out[0]]:.2f} rad"
        over = np.flatnonzero(np.abs(state.torque) > self.cfg.torque_factor * self.effort)
        if len(over):
            return f"torque {self.policy.joint_names[over[0]]} {state.torque[over[0]]:.0f} N·m"
        return None

    def _auto(self, now: float, state: Measured) -> None:
        elapsed = now - self.since
        if self.phase == Phase.ZERO_TORQUE:
            self.enter(Phase.DAMPING, now, "auto start")
        elif self.phase == Phase.DAMPING and elapsed >= self.cfg.damping_s \
                and self.events.fault is None and self.reference is None:  # once per run
            self.move_from = state.joint_pos.copy()
            self.enter(Phase.MOVE, now, "auto start")
        elif self.phase == Phase.HOLD and elapsed >= self.cfg.hold_s:
            self.enter(Phase.POLICY, now, "auto start")

    def _hold_gains(self) -> tuple[np.ndarray, np.ndarray]:
        k = self.cfg.hold_stiffness
        return self.policy.kp * k, self.policy.kd * np.sqrt(k)

    # -- the move to the start pose -------------------------------------------------------
    def move_pose(self, s: float) -> np.ndarray:
        """The pose a fraction ``s`` (smoothed) of the way, the arms swung out mid-way."""
        q = self.move_from + s * (self.start_pose - self.move_from)
        q[self.shoulder_roll] += self.outward * self.cfg.arm_swing_rad * np.sin(np.pi * s)
        return np.clip(q, self.low, self.high)

    # -- one tick -------------------------------------------------------------------------
    def tick(self, now: float, state: Measured | None) -> np.ndarray:
        """The command for this control period."""
        if self.phase in (Phase.MOVE, Phase.HOLD, Phase.POLICY):  # damping is the safe state
            fault = self._safety(now, state)
            if fault is not None:
                self.events.fault = fault
                self.enter(Phase.DAMPING, now, fault)
        if self.cfg.auto_start and state is not None and self.events.fault is None:
            self._auto(now, state)
        if self.phase == Phase.MOVE and now - self.since >= self.cfg.move_s:
            self.enter(Phase.HOLD, now, "pose reached")
        finished = self.clip is not None and self.frame >= self.clip.frames - 1
        unattended_fault = self.cfg.auto_start and self.events.fault is not None
        if self.phase == Phase.DAMPING and (finished or unattended_fault) \
                and now - self.since >= self.cfg.end_s:
            self.enter(Phase.DONE, now, "fault" if unattended_fault else "clip finished")
        if self.phase == Phase.MOVE:
            s = min((now - self.since) / self.cfg.move_s, 1.0)
            s = s * s * (3 - 2 * s)  # smooth start and stop
            return self.command(self.move_pose(s), *self._hold_gains())
        if self.phase == Phase.HOLD:
            return self.command(self.start_pose, *self._hold_gains())
        if self.phase == Phase.POLICY and state is not None:
            return self._policy(now, state)
        if self.phase in (Phase.DAMPING, Phase.DONE):
            return self.damping(state)
        return self.zero_torque()

    def _anchor_rot(self, state: Measured) -> np.ndarray:
        """The anchor body's orientation from the IMU and the encoders (forward kinematics)."""
        d = self.data
        d.qpos[3:7] = _matrix_quat(state.pelvis_rot)
        d.qpos[self.robot.qpos_adr] = state.joint_pos
        mujoco.mj_kinematics(self.model, d)
        return d.xmat[self.anchor + 1].reshape(3, 3).copy()

    def _policy(self, now: float, state: Measured) -> np.ndarray:
        p, obs = self.policy, self.observation
        if self.clip is None:
            raise AmsError("the policy phase needs a clip to track (--motion)")
        anchor_rot = self._anchor_rot(state)
        prop = obs.proprioception(state.joint_pos, state.joint_vel, state.pelvis_rot,
                                  state.gyro, self.action)
        if self.reference is None:  # the first policy tick: frame 0, facing the robot's way
            ref0 = quat_matrices(self.clip.body_quat_w[0, self.anchor])
            self.events.yaw = yaw_of(anchor_rot) - yaw_of(ref0)
            self.reference = Reference(self.clip, self.anchor, self.events.yaw,
                                       obs.future_steps)
            obs.start(prop)
            if self.estimator is not None:  # the robot stands where the turned clip starts
                start = rotation_z(self.events.yaw) @ self.clip.root_pos[0]
                self.estimator.reset(state.pelvis_rot, state.joint_pos, start[:2])
                self.filtered_at = state.time
        else:
            obs.push(prop)
        self.events.policy_ticks.append((state.time, self.frame))
        nxt = min(self.frame + 1, self.clip.frames - 1)
        estimate = self.estimator.estimate() if self.estimator is not None else None
        action, target = p.act(obs.vector(self.reference, self.frame, anchor_rot, estimate),
                               self.clip.joint_pos[nxt], self.frame)
        target = np.clip(target, self.target_low, self.target_high)
        self.frame, self.action = nxt, action
        if self.frame >= self.clip.frames - 1:
            self.enter(Phase.DAMPING, now, "clip finished")
        return self.command(target, p.kp, p.kd)

    # -- messages -------------------------------------------------------------------------
    def command(self, q: np.ndarray, kp: np.ndarray, kd: np.ndarray,
                enable: bool = True) -> np.ndarray:
        rec = np.zeros((), protocol.LOW_CMD)
        # The G1 takes commands only with the machine mode it reports (unitree_sdk2's
        # examples copy it from LowState_); mode_pr 0: the ankles in pitch/roll (PR) mode.
        rec["mode_machine"] = self.mode_machine
        motor = rec["motor_cmd"]
        motor["mode"][self.slots] = protocol.MODE_ENABLE if enable else 0
        motor["q"][self.slots] = q
        motor["kp"][self.slots] = kp
        motor["kd"][self.slots] = kd
        return protocol.seal(rec)

    def damping(self, state: Measured | None) -> np.ndarray:
        q = state.joint_pos if state is not None else np.zeros(len(self.slots))
        zeros = np.zeros(len(self.slots))
        return self.command(q, zeros, np.full(len(self.slots), self.cfg.damping_kd))

    def zero_torque(self) -> np.ndarray:
        zeros = np.zeros(len(self.slots))
        return self.command(zeros, zeros, zeros)

    def measure(self, rec: np.ndarray, now: float) -> Measured | None:
        """A received LowState_ record, or None (and counted) if its CRC is wrong."""
        self.events.states += 1
        if not protocol.crc_ok(rec):
            self.events.crc_dropped += 1
            return None
        self.mode_machine = int(rec["mode_machine"])
        motors = rec["motor_state"][self.slots]
        imu = rec["imu_state"]
        state = Measured(time=now, joint_pos=motors["q"].astype(float),
                         joint_vel=motors["dq"].astype(float),
                         torque=motors["tau_est"].astype(float),
                         pelvis_rot=quat_matrices(imu["quaternion"].astype(float)),
                         gyro=imu["gyroscope"].astype(float),
                         accel=imu["accelerometer"].astype(float))
        self._filter(state)
        return state

    def _filter(self, state: Measured) -> None:
        """Every valid state into the base-state filter while the policy runs (it starts
        on the policy's first tick)."""
        last = self.filtered_at
        if self.estimator is None or last is None or self.phase != Phase.POLICY \
                or state.time <= last:
            return
        self.estimator.update(state.time - last, state.pelvis_rot, state.gyro, state.accel,
                              state.joint_pos, state.joint_vel, state.torque)
        self.filtered_at = state.time
        self.events.filtered += 1


def _matrix_quat(rot: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    return quat
