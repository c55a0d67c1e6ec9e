"""The paper's metrics for a run through `ams robot sim`: the robot's recorded bodies, matched
by time to the frames the controller stepped, against the clip turned and moved to where the
robot stood when the policy started (the student sees no world position, so it tracks the
clip relative to its start)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ams.deploy.observation import rotation_z
from ams.evaluate.metrics import Rollout, RolloutMetrics, evaluate_rollout, joint_overrun
from ams.motion.clip import Clip
from ams.task.config import ObservationConfig


def score_run(record: dict, summary: dict, clip: Clip, body_names: list[str],
              tracked: list[str], feet: tuple[str, str],
              joint_limits: np.ndarray | None = None) -> RolloutMetrics:
    """``record``: the robot sim's .npz arrays; ``summary``: `run_deploy`'s summary;
    ``joint_limits`` (J, 2): the joint overrun from a record's ``joint_pos`` too."""
    ticks = np.array(summary["policy_ticks"], dtype=float)  # (K, 2): state time, frame
    if len(ticks) < 2:
        raise ValueError("the policy never ran: nothing to score")
    times = record["time"]
    # The state one period after the last command is the clip's last frame.
    period = float(np.median(np.diff(ticks[:, 0])))
    # On a fault, the last state is the one the guard read: the newest at the fault's
    # tick, which over DDS can come a few ms after the period (a late tick).
    last = max(ticks[-1, 0] + period, _fault_time(summary) or 0.0)
    at = np.r_[ticks[:, 0], last]
    frames = np.r_[ticks[:, 1], min(ticks[-1, 1] + 1, clip.frames - 1)].astype(int)
    # The newest recorded state at each of those times; the last time is a sum, which can
    # round below the physics step it names and pick the step before (the one a guard
    # stopped on would be missed), hence the microsecond.
    rows = np.clip(np.searchsorted(times, at + 1e-6, side="right") - 1, 0, len(times) - 1)
    index = [body_names.index(b) for b in tracked]
    foot = [body_names.index(f) for f in feet]
    body = record["body_pos"][rows]  # (K, B, 3)
    turn = rotation_z(summary["yaw"])
    ref = clip.body_pos_w[frames] @ turn.T
    ref += (body[0, 0] - ref[0, 0]) * np.array([1.0, 1.0, 0.0])  # start where the robot is
    dt = np.diff(times[rows])[:, None, None]
    foot_pos = body[:, foot]
    foot_vel = np.diff(foot_pos, axis=0) / np.maximum(dt, 1e-6)
    threshold = ObservationConfig().contact_threshold_n
    overrun = joint_overrun(record["joint_pos"][rows][1:], joint_limits) \
        if joint_limits is not None and "joint_pos" in record else None
    # Frame 0 is where both start; the metrics count the frames after it, as ams play does.
    metrics = evaluate_rollout(Rollout(
        name=clip.name, source=clip.source, split="robot-sim", body_pos=body[1:, index],
        ref_body_pos=ref[1:, index], contacts=record["foot_force"][rows][1:] > threshold,
        ref_contacts=clip.contacts[frames][1:], foot_vel=foot_vel, fps=clip.fps,
        joint_overrun=overrun))
    if metrics.success and frames[-1] < clip.frames - 1:
        # A guard (tilt, joint range, torque, watchdog) stopped the policy before the
        # clip's end, still within 0.5 m: the clip is not tracked end to end.
        return dataclasses.replace(metrics, success=False,
                                   failure_cause=summary.get("fault") or "stopped")
    return metrics


def _fault_time(summary: dict) -> float | None:
    """When the controller damped on its fault (a transition's time), if it did."""
    fault = summary.get("fault")
    return next((float(t) for t, phase, why in summary.get("transitions", [])
                 if phase == "damping" and why == fault), None) if fault else None
