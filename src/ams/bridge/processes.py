"""`ams play --start dds`: a clip through the two real processes a robot run uses — `ams robot
sim` and `ams deploy --auto-start`, speaking CycloneDDS on loopback in real time — scored with
the paper's metrics from the robot's record (`score.score_run`). What lockstep (`ams play
--start bridge`) leaves out shows here: the two clocks, late commands and states, scheduling."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from ams.bridge import protocol
from ams.bridge.controller import DeployConfig
from ams.bridge.score import score_run
from ams.deploy.policy_file import PolicyFile
from ams.errors import AmsError, last_line
from ams.evaluate.metrics import RolloutMetrics
from ams.motion.clip import Clip
from ams.robot.model import Robot

# Seconds the robot sim may run past the auto start and the clip before it stops itself:
# only a cap for a controller that never finishes (the run ends when `ams deploy` does).
SIM_MARGIN_S = 30.0
DEPLOY_TIMEOUT_S = 600.0  # one clip's `ams deploy`; beyond it the run is called hung


def process_rollout(policy_path: Path, policy: PolicyFile, robot: Robot, clip: Clip,
                    clip_path: Path, split: str, workdir: Path,
                    domain: int = protocol.DEFAULT_DOMAIN, stiff_limits: bool = False,
                    band_s: float | None = None) -> RolloutMetrics:
    """Run ``clip_path`` (the file of ``clip``) through `ams robot sim --record` and `ams
    deploy --auto-start --log`, both kept in ``workdir`` as ``<clip>.npz`` and
    ``<clip>.json``, with each process's output as ``<clip>.robot_sim.txt`` and
    ``<clip>.deploy.txt``; the metrics as ``split``. ``band_s``: the robot sim's band (None: its
    default, which lets go as the policy starts)."""
    workdir.mkdir(parents=True, exist_ok=True)
    record, log = workdir / f"{clip.name}.npz", workdir / f"{clip.name}.json"
    for stale in (record, log):  # a previous run's files must not be scored as this one's
        stale.unlink(missing_ok=True)
    ams = [sys.executable, "-m", "ams.cli"]
    duration = DeployConfig().auto_start_s + clip.frames / clip.fps + SIM_MARGIN_S
    sim_args = [*ams, "robot", "sim", "--robot", policy.robot, "--domain", str(domain),
                "--record", str(record), "--duration", f"{duration:.1f}"]
    sim_args += ["--stiff-limits"] if stiff_limits else []
    sim_args += ["--band", str(band_s)] if band_s is not None else []
    sim = subprocess.Popen(sim_args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    try:
        deploy = subprocess.run([*ams, "deploy", str(policy_path), "--motion", str(clip_path),
                                 "--auto-start", "--domain", str(domain), "--log", str(log)],
                                capture_output=True, text=True, timeout=DEPLOY_TIMEOUT_S)
    finally:
        sim.send_signal(signal.SIGINT)  # it writes its record on the way out
        sim_out, _ = sim.communicate(timeout=120)
    # Both processes' own output beside the record: the robot sim's real-time factor says
    # whether the CPU kept its clock, ams deploy's line its late commands and loop times.
    (workdir / f"{clip.name}.robot_sim.txt").write_text(sim_out)
    (workdir / f"{clip.name}.deploy.txt").write_text(deploy.stdout + deploy.stderr)
    if deploy.returncode != 0 or not log.exists():
        why = last_line(deploy.stdout + deploy.stderr)
        raise AmsError(f"{clip.name}: ams deploy failed: {why}")
    if not record.exists():
        raise AmsError(f"{clip.name}: ams robot sim wrote no record: {last_line(sim_out)}")
    summary = json.loads(log.read_text())
    with np.load(record) as arrays:
        metrics = score_run(dict(arrays), summary, clip, robot.body_names, policy.body_names,
                            robot.foot_bodies, robot.joint_limits)
    return dataclasses.replace(metrics, split=split)
