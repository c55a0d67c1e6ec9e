"""The real-G1 bridge: the protocol's layout and CRC, the controller's state machine, and two
real processes on loopback (`ams robot sim` and `ams deploy`) speaking CycloneDDS 0.10.2."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ams.bridge import protocol
from ams.bridge.controller import Controller, DeployConfig, Measured, Phase
from ams.deploy.policy_file import load_policy_file
from ams.deploy.run import play_policy
from ams.motion.library import Library

from .conftest import run_ams, swapped_joint_policy


def test_messages_have_the_robots_c_layout_and_crc():
    # The C structs' sizes, padding included (unitree_hg LowCmd_ and LowState_).
    assert protocol.LOW_CMD.itemsize == 1004 and protocol.LOW_STATE.itemsize == 2092
    assert protocol.crc32_mpeg2(b"123456789") == 0x0376E6E7  # CRC-32/MPEG-2 check value
    cmd = np.zeros((), protocol.LOW_CMD)
    cmd["motor_cmd"]["q"][:5] = [0.1, -0.2, 0.3, 0.0, 1.5]
    assert protocol.crc_ok(protocol.seal(cmd))
    cmd["motor_cmd"]["kp"][3] = 40.0  # any change after sealing is caught
    assert not protocol.crc_ok(cmd)


def test_the_23_dof_robot_uses_the_real_g1_motor_slots(g1_23):
    slots = protocol.motor_indices(g1_23.joint_names, "g1-29")
    assert slots.tolist() == [*range(13), 15, 16, 17, 18, 19, 22, 23, 24, 25, 26]
    assert protocol.motor_indices(g1_23.joint_names, "contiguous").tolist() == list(range(23))


def _measured(robot, t, **change):
    values = {"time": t, "joint_pos": robot.default_joint_pos.copy(),
              "joint_vel": np.zeros(robot.num_dof), "torque": np.zeros(robot.num_dof),
              "pelvis_rot": np.eye(3), "gyro": np.zeros(3), "accel": np.array([0, 0, 9.81])}
    values.update(change)
    return Measured(**values)


@pytest.mark.slow
def test_the_state_machine_moves_runs_and_drops_to_damping_on_faults(runs, g1_23):
    policy = load_policy_file(runs / "student.onnx")
    clip = Library.open(runs / "lib").load("standing")
    cfg = DeployConfig(auto_start=True)
    ctl = Controller(policy, g1_23, clip, cfg)
    t = 0.0
    cmd = ctl.tick(t, None)
    assert ctl.phase == Phase.ZERO_TORQUE and not cmd["motor_cmd"]["kp"].any()
    while ctl.phase != Phase.POLICY:
        t += 0.02
        cmd = ctl.tick(t, _measured(g1_23, t))
        assert protocol.crc_ok(cmd)
    assert [p for _, p, _ in ctl.events.transitions] == ["damping", "move", "hold", "policy"]
    slots = ctl.slots
    for _ in range(5):
        t += 0.02
        q = ctl.tick(t, _measured(g1_23, t))["motor_cmd"]["q"][slots]
        assert np.all((q >= ctl.target_low - 1e-6) & (q <= ctl.target_high + 1e-6))
    t += 0.02
    cmd = ctl.tick(t + cfg.watchdog_s + 0.01, _measured(g1_23, t))  # its state went stale
    assert ctl.phase == Phase.DAMPING and ctl.events.fault.startswith("stale state")
    assert not cmd["motor_cmd"]["kp"].any() and cmd["motor_cmd"]["kd"][slots].all()
    tilted = Controller(policy, g1_23, clip, cfg)
    tilted.enter(Phase.HOLD, 0.0)
    side = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # pelvis rolled 90°
    tilted.tick(0.02, _measured(g1_23, 0.02, pelvis_rot=side))
    assert tilted.phase == Phase.DAMPING and tilted.events.fault.startswith("tilt")


def test_policy_targets_pass_the_joint_range_up_to_where_the_motor_saturates(runs, g1_23):
    """Training sends the policy's PD targets unclipped (a stance ankle at its limit is
    pushed by a target past it); the controller sends them alike, bounded only where the
    motor saturates at the range's edge (effort / kp past it)."""
    policy = load_policy_file(runs / "student_zero.onnx")  # actions 0: targets = reference
    clip = Library.open(runs / "lib").load("standing")
    ankle, knee = (g1_23.joint_names.index(n)
                   for n in ("left_ankle_pitch_joint", "right_knee_joint"))
    low = g1_23.joint_limits[:, 0]
    reach = g1_23.effort_limit / policy.kp
    clip.joint_pos[:, ankle] = low[ankle] - 0.5 * reach[ankle]
    clip.joint_pos[:, knee] = low[knee] - 3.0 * reach[knee]
    ctl = Controller(policy, g1_23, clip, DeployConfig())
    ctl.enter(Phase.POLICY, 0.0)
    q = ctl.tick(0.0, _measured(g1_23, 0.0))["motor_cmd"]["q"][ctl.slots]
    assert ctl.phase == Phase.POLICY
    assert q[ankle] == pytest.approx(low[ankle] - 0.5 * reach[ankle], abs=1e-5)
    assert q[knee] == pytest.approx(low[knee] - reach[knee], abs=1e-5)


def _squat_clip(robot):
    """Half a second of a squat with an arm held forward, feet flat on the floor: a first
    pose lower than the keyframe's, whose arm sags under gravity at the policy's gains."""
    import mujoco

    from ams.motion.clip import clip_from_joints
    from ams.robot.floor import collision_geoms
    from ams.synth.sampling import lowest_point_z

    joints = robot.default_joint_pos.copy()
    for side in ("left", "right"):
        for name, q in (("hip_pitch", -0.4), ("knee", 0.9), ("ankle_pitch", -0.5)):
            joints[robot.joint_names.index(f"{side}_{name}_joint")] = q
    joints[robot.joint_names.index("right_shoulder_pitch_joint")] = 0.6
    model = robot.model
    data = mujoco.MjData(model)
    data.qpos[:3], data.qpos[3:7] = robot.default_root_pos, [1.0, 0.0, 0.0, 0.0]
    data.qpos[robot.qpos_adr] = joints
    mujoco.mj_kinematics(model, data)
    root = robot.default_root_pos.copy()
    root[2] -= lowest_point_z(model, data, np.array(collision_geoms(model))).min()
    frames = 25
    return clip_from_joints(robot, name="squat", fps=50.0, root_pos=np.tile(root, (frames, 1)),
                            root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
                            joint_pos=np.tile(joints, (frames, 1)))


@pytest.mark.slow
def test_the_auto_start_hands_the_policy_the_clips_first_pose_standing(runs, g1_23):
    """Controller and robot sim in lockstep through damping, move and hold: when the policy
    starts, the robot stands in the clip's first pose on its own feet, as a training
    episode begins (before, the band held it 3 cm above the floor, the arm 0.45 rad low)."""
    clip = _squat_clip(g1_23)
    sim, ctl = _auto_start(load_policy_file(runs / "student.onnx"), g1_23, clip)
    assert ctl.events.fault is None
    assert abs(sim.data.qpos[2] - clip.body_pos_w[0, 0, 2]) < 0.01
    assert np.abs(sim.data.qpos[g1_23.qpos_adr] - clip.joint_pos[0]).max() < 0.1
    assert sim.foot_forces().sum() > 0.8 * g1_23.mass_kg * 9.81


def test_play_from_the_bridges_start_runs_its_auto_start_in_lockstep(runs):
    """`ams play --start bridge`: the zero-action student (PD on the reference) stands
    through the bridge's damping, move, hold and band as it does from the clip's first
    state, scored as a bridge run; a command latency changes what it does there."""
    args = (runs / "student_zero.onnx", runs / "lib" / "standing.npz")
    exact = play_policy(*args)["clips"][0]
    bridge = play_policy(*args, start="bridge")
    late = play_policy(*args, start="bridge", latency_ms=10.0)["clips"][0]
    clip = bridge["clips"][0]
    assert bridge["start"] == "bridge" and bridge["estimator"] == "controller"
    assert clip["success"] and clip["success"] == exact["success"]
    assert clip["frames"] == exact["frames"]
    # It starts from the band's hold, not the clip's exact state, within the start noise.
    assert clip["g_mpjpe_mm"] != exact["g_mpjpe_mm"]
    assert clip["g_mpjpe_mm"] < exact["g_mpjpe_mm"] + 100.0
    assert late["g_mpjpe_mm"] != clip["g_mpjpe_mm"]
    result = run_ams("play", args[0], "--motion", args[1], "--start", "sideways")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "--start" in lines[0]
    # Over DDS the latency is the processes' own: a simulated one on top is refused.
    result = run_ams("play", args[0], "--motion", args[1], "--start", "dds", "--latency-ms", "5")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "--latency-ms" in lines[0]


def _auto_start(policy, robot, clip, cfg=None):
    """Controller and robot sim in lockstep until the policy's first tick."""
    from ams.bridge.lockstep import run_lockstep
    from ams.bridge.robot_sim import RobotSim, RobotSimConfig

    sim = RobotSim(robot, RobotSimConfig())
    ctl = Controller(policy, robot, clip, cfg or DeployConfig(auto_start=True))
    run_lockstep(ctl, sim, limit_s=10.0, until=Phase.POLICY)
    assert ctl.phase == Phase.POLICY, ctl.events.transitions
    return sim, ctl


def test_the_move_swings_the_arms_clear_of_the_hips(runs, g1_23):
    """A first pose with the right arm behind the hip (a synthetic clip's): on the straight
    joint-space path the lagging hand catches on the hip and the arm starts the policy far
    short of the pose; with the arms swung out mid-move it arrives."""
    from ams.motion.clip import clip_from_joints

    joints = g1_23.default_joint_pos.copy()
    for name, q in (("shoulder_pitch", 0.81), ("shoulder_roll", 0.15),
                    ("shoulder_yaw", 0.25), ("elbow", 0.72)):
        joints[g1_23.joint_names.index(f"right_{name}_joint")] = q
    frames = 25
    clip = clip_from_joints(g1_23, name="arm_back", fps=50.0,
                            root_pos=np.tile(g1_23.default_root_pos, (frames, 1)),
                            root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
                            joint_pos=np.tile(joints, (frames, 1)))
    policy = load_policy_file(runs / "student.onnx")
    shoulder = g1_23.qpos_adr[g1_23.joint_names.index("right_shoulder_pitch_joint")]
    straight, _ = _auto_start(policy, g1_23, clip, DeployConfig(auto_start=True,
                                                                 arm_swing_rad=0.0))
    swung, _ = _auto_start(policy, g1_23, clip)
    assert 0.81 - straight.data.qpos[shoulder] > 0.2
    assert abs(0.81 - swung.data.qpos[shoulder]) < 0.1


# -- two real processes on loopback ------------------------------------------------------

def _robot_sim(tmp_path, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ams.cli", "robot", "sim", "--record",
                             str(tmp_path / "robot.npz"), "--duration", "30", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _deploy(runs, tmp_path, *extra, policy="student.onnx") -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ams.cli", "deploy", runs / policy,
                             "--motion", runs / "lib" / "standing.npz", "--auto-start", "--log",
                             tmp_path / "deploy.json", *map(str, extra)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(robot: subprocess.Popen, deploy: subprocess.Popen, tmp_path) -> dict:
    out, _ = deploy.communicate(timeout=120)
    robot.send_signal(signal.SIGINT)
    robot.communicate(timeout=60)
    assert deploy.returncode == 0, out
    return json.loads((tmp_path / "deploy.json").read_text())


def test_a_run_a_guard_stopped_is_not_tracked_end_to_end(g1_23):
    """A run whose bodies followed the clip exactly but whose policy a guard stopped half
    way is not a success; the same run to the clip's last frame is."""
    from ams.bridge.score import score_run

    clip = _squat_clip(g1_23)

    def run(last_frame: int, fault: str | None, late_steps: int = 0):
        # As the lockstep records: every 5-ms physics step, times k·dt, a tick each fourth;
        # ``late_steps``: the tick after the last comes that many steps late (over DDS).
        ticks = [(4 * f * 0.005, f) for f in range(last_frame)]  # the frame each stepped
        steps = np.arange(4 * last_frame + 1 + late_steps)  # ... to the state after the last one
        frames = np.minimum(steps // 4, last_frame)
        joints = np.clip(clip.joint_pos[frames], *g1_23.joint_limits.T)
        joints[-1, ankle] = g1_23.joint_limits[ankle, 1] + 0.07  # the guard's reading
        record = {"time": steps * 0.005,
                  "body_pos": clip.body_pos_w[frames],
                  "foot_force": np.full((len(frames), 2), 300.0), "joint_pos": joints}
        summary = {"policy_ticks": ticks, "yaw": 0.0, "fault": fault,
                   "transitions": [(steps[-1] * 0.005, "damping", fault)] if fault else []}
        return score_run(record, summary, clip, g1_23.body_names, list(clip.body_names),
                         g1_23.foot_bodies, g1_23.joint_limits)

    ankle = g1_23.joint_names.index("left_ankle_pitch_joint")
    whole = run(clip.frames - 1, None)
    assert whole.success and whole.frames == clip.frames - 1 and whole.g_mpjpe_mm < 1e-3
    # Stopped after frame 10: the last tick's time plus a period, 0.18 + 0.02, rounds below
    # 0.2 s, the step the guard stopped on.
    fault = "joint left_ankle_pitch_joint at 0.59 rad"
    stopped = run(10, fault)
    assert not stopped.success and stopped.failure_cause == fault
    assert stopped.g_mpjpe_mm < 1e-3  # what it ran, it tracked
    assert stopped.joint_overrun_rad == pytest.approx(0.07)  # the state it stopped on
    # A late tick (two processes: 5 ms past the period) read a newer state than the one a
    # period after the last command; the overrun is the one the guard read (S20RG's
    # `_000004`: scored 0.019 rad past where the guard saw 0.08).
    late = run(10, fault, late_steps=1)
    assert not late.success and late.joint_overrun_rad == pytest.approx(0.07)


@pytest.mark.slow
def test_the_policy_tracks_in_the_robot_sim_as_in_play(runs, g1_23, tmp_path):
    """`ams play --start dds`: the clip through `ams robot sim` and `ams deploy
    --auto-start`, two processes on DDS, scored from the robot's record as ams play scores
    its own rollout."""
    from ams.bridge.score import score_run

    # The band lets go a quarter of a second after the policy starts (auto start: the
    # policy at 3 s after the first stiff command, the band's default release): released at
    # that very instant, the robot sagged into the first frames or not by the two processes'
    # timing, and the outcome with it; released before, it falls in the hold.
    policy_path = runs / "student_zero.onnx"
    clip_path = runs / "lib" / "standing.npz"
    result = play_policy(policy_path, clip_path, tmp_path, start="dds", band_s=3.25)
    mine = result["clips"][0]
    summary = json.loads((tmp_path / "dds" / "standing.json").read_text())
    clip = Library.open(runs / "lib").load("standing")
    assert summary["phase"] == "done" and summary["fault"] is None
    assert summary["frames_run"] == clip.frames - 1 and summary["crc_dropped"] == 0
    played = play_policy(policy_path, clip_path)["clips"][0]
    assert mine["success"] == played["success"] and mine["frames"] == played["frames"]
    # ams play starts on the clip's first state; here the robot leaves the band with its legs
    # unloaded, the PD's sag under gravity still in them (~0.06 rad at the hips), so errors
    # grow faster; the exact equality of the two paths is the lockstep test's.
    assert mine["g_mpjpe_mm"] < played["g_mpjpe_mm"] + 100.0
    assert summary["command_hz"] > 40 and summary["state_hz"] > 100
    # The files written are the run's: the record kept beside the log scores the same.
    policy = load_policy_file(policy_path)
    with np.load(tmp_path / "dds" / "standing.npz") as record:
        again = score_run(dict(record), summary, clip, g1_23.body_names, policy.body_names,
                          g1_23.foot_bodies, g1_23.joint_limits)
    assert again.g_mpjpe_mm == pytest.approx(mine["g_mpjpe_mm"])
    assert result["start"] == "dds" and result["groups"]["all"]["motions"] == 1
    assert (tmp_path / "play_per_clip.csv").exists()
    sim_says = (tmp_path / "dds" / "standing.robot_sim.txt").read_text()
    assert "real_time_factor" in sim_says and "done" in (tmp_path / "dds" /
                                                         "standing.deploy.txt").read_text()


def _lockstep(policy_path, lib, robot, estimator="perfect"):
    """ams play's player on the library's standing clip, and a robot sim and controller
    started from the player's first state, in the policy phase; the player's first
    observation."""
    from ams.bridge.robot_sim import RobotSim, RobotSimConfig
    from ams.deploy.play import Player
    from ams.robot.model import derive_after_substeps

    policy = load_policy_file(policy_path)
    clip = Library.open(lib).load("standing")
    player = Player(policy, robot, estimator=estimator)
    obs = player.reset(clip)
    sim = RobotSim(robot, RobotSimConfig(band_s=0))
    sim.data.qpos[:], sim.data.qvel[:] = player.data.qpos, player.data.qvel
    derive_after_substeps(sim.model, sim.data)
    ctl = Controller(policy, robot, clip, DeployConfig())
    ctl.enter(Phase.POLICY, 0.0)
    return player, obs, sim, ctl, clip


@pytest.mark.slow
def test_the_protocol_path_steps_the_robot_exactly_as_play(runs, g1_23):
    """Controller and robot sim in lockstep (no DDS, no clock): the same bodies as ams play
    but for the messages' float32 rounding."""
    player, obs, sim, ctl, clip = _lockstep(runs / "student.onnx", runs / "lib", g1_23)
    for k in range(clip.frames - 1):
        sim.apply(ctl.tick(0.02 * k, ctl.measure(sim.fill_state(), 0.02 * k)))
        for _ in range(player.decimation):
            sim.step()
        obs = player.step(obs)
        np.testing.assert_allclose(sim.data.xpos, player.data.xpos, atol=2e-3)
    assert ctl.phase == Phase.DAMPING and ctl.events.fault is None


@pytest.mark.slow
def test_a_paused_robot_drops_the_controller_to_damping(runs, tmp_path):
    robot = _robot_sim(tmp_path)
    deploy = _deploy(runs, tmp_path)
    for line in deploy.stdout:  # wait for the policy to start
        if "policy:" in line:
            break
    time.sleep(0.3)
    os.kill(robot.pid, signal.SIGSTOP)
    paused = time.monotonic()
    try:
        summary = _finish_paused(deploy, robot, tmp_path)
    finally:
        os.kill(robot.pid, signal.SIGCONT)
        robot.send_signal(signal.SIGINT)
        robot.communicate(timeout=60)
    assert summary["fault"].startswith("stale state")
    fault_time = next(t for t, phase, why in summary["transitions"] if why == summary["fault"])
    # The watchdog period, one control period to see it, and scheduling slack.
    assert fault_time - paused < DeployConfig().watchdog_s + 0.02 + 0.1


def _finish_paused(deploy, robot, tmp_path) -> dict:
    deploy.communicate(timeout=120)
    assert deploy.returncode == 0
    return json.loads((tmp_path / "deploy.json").read_text())


@pytest.mark.slow
def test_states_with_a_wrong_crc_are_dropped_and_counted(runs, tmp_path):
    robot = _robot_sim(tmp_path, "--bad-crc-every", "7")
    summary = _finish(robot, _deploy(runs, tmp_path), tmp_path)
    assert summary["crc_dropped"] > 0 and summary["fault"] is None
    assert abs(summary["crc_dropped"] / summary["states"] - 1 / 7) < 0.05


@pytest.mark.slow
def test_every_state_reaches_the_base_state_filter_with_its_own_time(lookahead_runs,
                                                                     tmp_path):
    """The robot sends ~4 states per control period: each is measured as it arrives, so
    the filter steps on each (it had taken only the oldest of each tick's batch, the
    others stamped with the same time)."""
    summary = _finish(_robot_sim(tmp_path), _deploy(lookahead_runs.parent, tmp_path,
                                                    policy="lookahead.onnx"), tmp_path)
    ticks = len(summary["policy_ticks"])
    assert ticks > 10 and summary["filtered_states"] >= 3 * (ticks - 1)


@pytest.mark.slow
def test_deploy_refuses_a_policy_for_another_joint_order(runs, tmp_path):
    swapped_joint_policy(runs / "student.onnx", tmp_path / "swapped.onnx")
    result = run_ams("deploy", tmp_path / "swapped.onnx", "--motion",
                     runs / "lib" / "standing.npz", "--auto-start")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "joint order" in lines[0]


@pytest.mark.slow
def test_a_base_state_policy_runs_on_the_filter_exactly_as_play_does(lookahead_runs, g1_23):
    """A student that observes the base state, controller and robot sim in lockstep with
    every physics step's state measured: the same bodies as ``ams play --estimator
    kinematic`` but for float32 rounding, and the filter's anchor near MuJoCo's."""
    player, obs, sim, ctl, clip = _lockstep(lookahead_runs.parent / "lookahead.onnx",
                                            lookahead_runs.parent / "lib", g1_23, "kinematic")
    policy = player.policy
    state = ctl.measure(sim.fill_state(), 0.0)
    dt = sim.model.opt.timestep
    anchor = g1_23.body_index(policy.anchor_body) + 1
    for k in range(clip.frames - 1):
        sim.apply(ctl.tick(k * player.decimation * dt, state))
        for j in range(player.decimation):
            sim.step()
            state = ctl.measure(sim.fill_state(), (k * player.decimation + j + 1) * dt)
        obs = player.step(obs)
        np.testing.assert_allclose(sim.data.xpos, player.data.xpos, atol=2e-3)
        estimate = ctl.estimator.estimate()
        assert np.linalg.norm(estimate.anchor_pos - sim.data.xpos[anchor]) < 0.03
    assert ctl.phase == Phase.DAMPING and ctl.events.fault is None


def test_a_stall_of_the_controller_shows_in_its_summary():
    # One 135 ms gap among 20 ms periods (as measured beside a training run): p99 of a short
    # run can hide it, the count of late commands and the longest period do not.
    from ams.bridge.run import late_commands, percentiles_ms

    sends = [0.0, 0.02, 0.04, 0.175, 0.195, 0.215]
    assert late_commands(sends, 0.02) == 1
    assert late_commands(sends[:3], 0.02) == 0
    assert percentiles_ms(list(np.diff(sends)))["max_ms"] == pytest.approx(135.0)
