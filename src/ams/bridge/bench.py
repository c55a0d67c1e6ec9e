"""`ams bench deploy`: the controller on loopback against `ams robot sim` in another process.

Reports the controller's loop latency (a tick's start → its command out, p50/p99) against
the policy's own inference time measured in the same run (the baseline: what the loop adds
to it), the age of the state each tick acts on, and the achieved command and state rates
against the 50 Hz policy and 500 Hz state targets."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ams.bridge.controller import DeployConfig
from ams.bridge.run import percentiles_ms, run_deploy
from ams.deploy.policy_file import load_policy_file
from ams.motion.clip import Clip, standing_clip
from ams.robot import load_robot

COMMAND_TARGET_HZ = 50.0
STATE_TARGET_HZ = 500.0  # the real G1's LowState_ rate


def bench_deploy(policy_path: Path, clip: Clip | None, seconds: float) -> dict:
    policy = load_policy_file(policy_path)
    robot = load_robot(policy.robot)
    clip = clip or standing_clip(robot, seconds, 1.0 / policy.control_period_s)
    obs = np.zeros((1, sum(t["size"] * t["history"] for t in policy.layout)), np.float32)
    inference = []
    for _ in range(200):
        start = time.perf_counter()
        policy(obs)
        inference.append(time.perf_counter() - start)
    sim = subprocess.Popen([sys.executable, "-m", "ams.cli", "robot", "sim", "--robot",
                            policy.robot, "--duration", str(seconds + 30)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        summary = run_deploy(policy_path, clip, DeployConfig(auto_start=True),
                             progress=lambda *_: None)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=60)
    baseline = percentiles_ms(inference)
    return {
        "policy": str(policy_path), "clip": clip.name, "policy_frames": summary["frames_run"],
        "fault": summary["fault"], "loop": summary["loop"], "inference": baseline,
        "state_age": summary["state_age"],
        "loop_over_inference_p50": summary["loop"]["p50_ms"] / baseline["p50_ms"],
        "command_hz": summary["command_hz"], "command_target_hz": COMMAND_TARGET_HZ,
        "command_ratio": summary["command_hz"] / COMMAND_TARGET_HZ,
        "command_period": summary["command_period"],
        "state_hz": summary["state_hz"], "state_target_hz": STATE_TARGET_HZ,
        "state_ratio": summary["state_hz"] / STATE_TARGET_HZ,
        "crc_dropped": summary["crc_dropped"],
    }
