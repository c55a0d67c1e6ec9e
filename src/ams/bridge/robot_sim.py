"""`ams robot sim`: a MuJoCo G1 that speaks the real robot's low-level protocol, so the
deployment controller is tested against the same messages it will meet on the robot.

Each physics step (the training's 200 Hz) it applies the newest valid LowCmd_ as the motor
drivers do (torque = kp·(q* − q) + kd·(dq* − dq) + τ, through MuJoCo's position actuators,
so the damping is integrated implicitly as in training), steps in real time (catching up
after a stall of up to 50 ms, as a robot's physics does not wait) and publishes
LowState_ (IMU quaternion, gyroscope, accelerometer, the 35 motor slots, tick, CRC). An
elastic band can hold the pelvis while the controller brings the robot to its pose.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ams.atomic import atomic_write
from ams.bridge import protocol
from ams.deploy.estimator import simulated_imu
from ams.robot import Robot
from ams.robot.model import derive_after_substeps, stiffen_joint_limits

# How far simulated time may fall behind the wall clock and still be caught up by stepping
# without pause; a longer stall (a starved CPU) is given up and counted as lost.
MAX_LAG_S = 0.05


@dataclass
class RobotSimConfig:
    domain: int = protocol.DEFAULT_DOMAIN
    interface: str = "lo"
    motor_map: str = protocol.DEFAULT_MOTOR_MAP
    # The band carries the robot's weight and holds the pelvis upright where it stands, feet
    # on the floor, until this long after the first command with stiffness, then lets go
    # over ``band_fade_s``. `ams deploy --auto-start` moves to its pose for 2 s and holds it
    # for 1 s, so the band lets go as the policy starts: PD on a pose alone does not keep
    # the G1 up for long (the zero-action policy falls within 3 s in `ams play` as well).
    # 0 turns the band off.
    band_s: float = 3.0
    band_fade_s: float = 0.0
    band_lift_m: float = 0.0  # hold the pelvis this much higher (feet off the floor)
    # From the first stiff command the band lowers the pelvis at this speed while the feet
    # carry less than ``band_load_share`` of the weight, as an operator lowers a robot on its
    # gantry until it stands: a clip's first pose is not the keyframe's height, and a robot
    # held 2-3 cm above the floor drops when the band lets go (measured: clips that `ams
    # play` tracks fell at frames 150-200). 0 keeps the pelvis at its first height.
    band_lower_m_s: float = 0.3
    band_load_share: float = 0.9
    band_stiffness: float = 1000.0  # N/m; N·m/rad about the upright
    # N·s/m; N·m·s/rad. Explicit forces: 200 N·m·s/rad on the pelvis diverged at 200 Hz.
    band_damping: float = 100.0
    band_angular_damping: float = 30.0
    duration_s: float | None = None  # stop after this many seconds (None: until a signal)
    bad_crc_every: int = 0  # fault injection for tests: corrupt every k-th LowState_ CRC
    record: Path | None = None  # body positions, foot forces, joints and times, as .npz
    stiff_limits: bool = False  # the joints' stops as stiff as MuJoCo keeps stable


class RobotSim:
    """One G1 in MuJoCo, its motors driven by LowCmd_ records."""

    def __init__(self, robot: Robot, cfg: RobotSimConfig):
        self.robot, self.cfg = robot, cfg
        self.model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
        if cfg.stiff_limits:
            stiffen_joint_limits(self.model)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("default").id)
        derive_after_substeps(self.model, self.data)
        self.slots = protocol.motor_indices(robot.joint_names, cfg.motor_map)
        self.qadr = robot.qpos_adr
        self.vadr = self.model.jnt_dofadr[self.model.actuator_trnid[:, 0]]
        self.feet = [robot.body_index(b) + 1 for b in robot.foot_bodies]
        self.anchor = self.data.qpos[:3] + np.array([0.0, 0.0, cfg.band_lift_m])
        if cfg.band_s > 0:
            self.data.qpos[:3] = self.anchor
            derive_after_substeps(self.model, self.data)
        self.band_release: float | None = None  # sim time the band lets go
        self.tau = np.zeros(robot.num_dof)
        self.kp = np.zeros(robot.num_dof)
        self.kd = np.zeros(robot.num_dof)
        self.enabled = np.zeros(robot.num_dof, dtype=bool)
        self.apply(np.zeros((), protocol.LOW_CMD))  # zero torque until told otherwise
        self.state = np.zeros((), protocol.LOW_STATE)
        self.published = 0

    def apply(self, cmd: np.ndarray) -> None:
        """Motor commands of the robot's joints (other slots are ignored, as on a 23-DoF G1)."""
        motor = cmd["motor_cmd"][self.slots]
        self.enabled = motor["mode"] == protocol.MODE_ENABLE
        on = self.enabled.astype(float)
        self.kp, self.kd = motor["kp"] * on, motor["kd"] * on
        m = self.model
        m.actuator_gainprm[:, 0] = self.kp
        m.actuator_biasprm[:, 1] = -self.kp
        m.actuator_biasprm[:, 2] = -self.kd
        self.data.ctrl[:] = motor["q"]
        self.tau = (motor["tau"] + self.kd * motor["dq"]) * on
        if self.band_release is None and self.cfg.band_s > 0 and np.any(self.kp > 0):
            self.band_release = self.data.time + self.cfg.band_s

    def band_share(self) -> float:
        """1 while the band holds, falling to 0 over the fade, 0 after (and with no band)."""
        if self.cfg.band_s <= 0:
            return 0.0
        if self.band_release is None:
            return 1.0
        fade = max(self.cfg.band_fade_s, 1e-9)
        return float(np.clip((self.band_release + fade - self.data.time) / fade, 0.0, 1.0))

    def _band(self) -> None:
        d, c = self.data, self.cfg
        share = self.band_share()
        d.xfrc_applied[1] = 0.0
        if share == 0.0:
            return
        weight = self.robot.mass_kg * -self.model.opt.gravity  # the band carries it
        if self.band_release is not None and \
                self.foot_forces().sum() < c.band_load_share * weight[2]:
            self.anchor[2] -= c.band_lower_m_s * self.model.opt.timestep
        d.xfrc_applied[1, :3] = share * (weight + c.band_stiffness * (self.anchor - d.qpos[:3])
                                         - c.band_damping * d.qvel[:3])
        up = d.xmat[1].reshape(3, 3)[:, 2]
        d.xfrc_applied[1, 3:] = share * (c.band_stiffness * np.cross(up, [0.0, 0.0, 1.0])
                                         - c.band_angular_damping * d.cvel[1, :3])

    def step(self) -> None:
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self.vadr] = self.tau
        self._band()
        mujoco.mj_step(self.model, d)
        derive_after_substeps(self.model, d)

    def fill_state(self) -> np.ndarray:
        """The LowState_ record of the current physics state, CRC sealed."""
        m, d, s = self.model, self.data, self.state
        imu = s["imu_state"]
        quat, imu["gyroscope"], imu["accelerometer"] = simulated_imu(m, d)
        imu["quaternion"] = quat  # w, x, y, z as the G1's IMU reports it
        from scipy.spatial.transform import Rotation

        imu["rpy"] = Rotation.from_quat(np.r_[quat[1:], quat[0]]).as_euler("xyz")
        motors = s["motor_state"]
        motors["mode"][self.slots] = self.enabled
        motors["q"][self.slots] = d.qpos[self.qadr]
        motors["dq"][self.slots] = d.qvel[self.vadr]
        motors["tau_est"][self.slots] = d.actuator_force + self.tau
        s["tick"] = int(round(d.time * 1000)) & 0xFFFFFFFF
        protocol.seal(s)
        self.published += 1
        if self.cfg.bad_crc_every and self.published % self.cfg.bad_crc_every == 0:
            s["crc"] ^= 0x1
        return s

    def foot_forces(self) -> np.ndarray:
        return np.linalg.norm(self.data.cfrc_ext[self.feet, 3:], axis=-1)


class Recording:
    """What a robot-sim run keeps for its score (ams.bridge.score): each physics step's
    time, the bodies' positions, the feet's contact forces and the joints' positions."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.bodies: list[np.ndarray] = []
        self.forces: list[np.ndarray] = []
        self.joints: list[np.ndarray] = []

    def add(self, now: float, sim: RobotSim) -> None:
        self.times.append(now)
        self.bodies.append(sim.data.xpos[1:].copy())
        self.forces.append(sim.foot_forces())
        self.joints.append(sim.data.qpos[sim.qadr].copy())

    def arrays(self) -> dict[str, np.ndarray]:
        """The record's arrays, as `ams robot sim --record` writes them (but the names)."""
        return {"time": np.array(self.times), "body_pos": np.stack(self.bodies),
                "foot_force": np.stack(self.forces), "joint_pos": np.stack(self.joints)}


def run_robot_sim(robot: Robot, cfg: RobotSimConfig, progress=print) -> dict:
    """Serve the robot in real time until the duration ends or SIGINT/SIGTERM; a summary."""
    from ams.bridge import messages

    sim = RobotSim(robot, cfg)
    link = messages.Link(cfg.domain, cfg.interface, protocol.LOWSTATE_TOPIC,
                         messages.LowState_, protocol.LOWCMD_TOPIC, messages.LowCmd_)
    stop = {"now": False}

    def on_signal(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    dt = sim.model.opt.timestep
    counts = {"commands": 0, "crc_dropped": 0, "states": 0, "late_steps": 0}
    recording = Recording()
    progress(f"robot sim: {robot.name}, domain {cfg.domain} on {cfg.interface}, "
             f"{1 / dt:.0f} Hz, motor map {cfg.motor_map}")
    start = time.monotonic()
    deadline = start
    sim_start, lost = sim.data.time, 0.0
    while not stop["now"]:
        newest = None
        for message in link.take():
            rec = messages.cmd_from_message(message)
            if protocol.crc_ok(rec):
                newest = rec
                counts["commands"] += 1
            else:
                counts["crc_dropped"] += 1
        if newest is not None:
            sim.apply(newest)
        sim.step()
        link.write(messages.state_to_message(sim.fill_state()))
        counts["states"] += 1
        now = time.monotonic()
        if cfg.record is not None:
            recording.add(now, sim)
        if cfg.duration_s is not None and now - start >= cfg.duration_s:
            break
        deadline += dt
        if deadline > now:
            time.sleep(deadline - now)
        else:
            # Behind: step again at once, so simulated time keeps up with the controller's
            # clock as a real robot's physics does; beyond MAX_LAG_S the time is given up.
            counts["late_steps"] += 1
            if now - deadline > MAX_LAG_S:
                lost += now - deadline
                deadline = now
    elapsed = time.monotonic() - start
    simulated = sim.data.time - sim_start
    summary = {**counts, "seconds": elapsed, "state_hz": counts["states"] / max(elapsed, 1e-9),
               "real_time_factor": simulated / max(elapsed, 1e-9), "lost_s": lost}
    if cfg.record is not None and recording.times:
        with atomic_write(cfg.record) as handle:
            arrays = recording.arrays()
            np.savez(handle, time=arrays["time"], body_pos=arrays["body_pos"],
                     foot_force=arrays["foot_force"], joint_pos=arrays["joint_pos"],
                     body_names=np.array(robot.body_names))
    return summary
