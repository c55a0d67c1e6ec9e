"""The bridge's controller and robot simulator on one simulated clock (`ams play --start
bridge`): the auto start from the robot's default pose on the lowering band, the guards
and the protocol's float32 records of `ams deploy` + `ams robot sim`, without DDS or a wall
clock. A run is deterministic and faster than real time, and is scored as a bridge run is
(`ams.bridge.score`), so what the bridge's start costs a policy is measured apart from the
two processes' timing; a command latency in physics steps stands for that timing."""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from ams.bridge.controller import Controller, DeployConfig, Phase
from ams.bridge.robot_sim import Recording, RobotSim, RobotSimConfig
from ams.bridge.score import score_run
from ams.deploy.policy_file import PolicyFile
from ams.evaluate.metrics import RolloutMetrics
from ams.motion.clip import Clip
from ams.robot import Robot
from ams.robot.model import latency_substeps

SLACK_S = 2.0  # simulated seconds past the auto start and the clip before a run is cut


def bridge_rollout(policy: PolicyFile, robot: Robot, clip: Clip, split: str = "train",
                   latency_ms: float = 0.0, deploy: DeployConfig | None = None,
                   sim_cfg: RobotSimConfig | None = None) -> RolloutMetrics:
    """One clip through the controller's auto start and policy phase on the robot sim;
    each command reaches the motors ``latency_ms`` after the state it answers (whole
    physics steps; 0: the same instant, as ``ams play`` without latency). ``deploy`` and
    ``sim_cfg``: the two processes' settings (default: theirs, with the auto start)."""
    cfg = deploy or DeployConfig(auto_start=True)
    if not cfg.auto_start:
        raise ValueError("a lockstep run has no keyboard: it needs the auto start")
    ctl = Controller(policy, robot, clip, cfg)
    sim = RobotSim(robot, sim_cfg or RobotSimConfig())
    dt = sim.model.opt.timestep
    latency_steps = latency_substeps(latency_ms, dt, round(policy.control_period_s / dt))
    limit_s = cfg.auto_start_s + cfg.end_s + clip.frames / clip.fps + SLACK_S
    recording = Recording()
    run_lockstep(ctl, sim, latency_steps, limit_s, recording=recording)
    events = ctl.events
    summary = {"policy_ticks": events.policy_ticks, "yaw": events.yaw, "fault": events.fault,
               "transitions": events.transitions}
    metrics = score_run(recording.arrays(), summary, clip, robot.body_names,
                        policy.body_names, robot.foot_bodies, robot.joint_limits)
    return dataclasses.replace(metrics, split=split)


def run_lockstep(ctl: Controller, sim: RobotSim, latency_steps: int = 0,
                 limit_s: float = float("inf"), until: Phase = Phase.DONE,
                 recording: Recording | None = None) -> None:
    """The controller ticking once a period on the sim's clock, each command acting
    ``latency_steps`` physics steps after the state it answers, until the controller
    enters ``until`` (before that tick's command acts) or ``limit_s`` simulated seconds
    pass; ``recording`` keeps each step's bodies and foot forces."""
    dt = sim.model.opt.timestep
    decimation = round(ctl.policy.control_period_s / dt)
    pending: deque[tuple[int, np.ndarray]] = deque()  # (step it acts from, command)
    state = ctl.measure(sim.fill_state(), 0.0)
    k = 0
    while k * dt < limit_s:
        if k % decimation == 0:
            command = ctl.tick(k * dt, state)
            if ctl.phase == until:
                return
            pending.append((k + latency_steps, command))
        while pending and pending[0][0] <= k:
            sim.apply(pending.popleft()[1])
        sim.step()
        k += 1
        if recording is not None:
            recording.add(k * dt, sim)
        state = ctl.measure(sim.fill_state(), k * dt)
