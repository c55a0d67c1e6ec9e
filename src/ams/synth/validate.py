"""Acceptance on the MuJoCo model itself: balance, floor, joint limits, drift, target.

The CoM comes from ``forward_kinematics`` (MuJoCo's subtree CoM) and floor contacts from
``mj_collision``, independent of the optimiser's residual code.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ams.robot import Robot
from ams.robot.kinematics import forward_kinematics
from ams.synth.config import SynthConfig
from ams.synth.references import References, rect_distance
from ams.synth.sampling import Sample

REASONS = ("solver failed", "joint limits", "support foot drift", "swing target missed",
           "balance", "floor penetration", "body on floor", "self collision", "joint velocity")


def balance_distance(cfg: SynthConfig, refs: References, com_xy: np.ndarray) -> np.ndarray:
    """d_t against the validation rectangle (both feet's hull while both are down)."""
    return rect_distance(com_xy, refs.rect_center, np.array(cfg.rect_val) + refs.rect_extra)


def contact_depths(robot: Robot, q: np.ndarray, support: str
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame, deepest penetration (m ≥ 0): floor by any geom, floor by non-support
    geoms, and body against body."""
    model = robot.model
    data = mujoco.MjData(model)
    support_body = model.body(robot.foot_bodies[0 if support == "left" else 1]).id
    deepest = np.zeros(len(q))
    other = np.zeros(len(q))
    bodies = np.zeros(len(q))
    for t in range(len(q)):
        data.qpos[:] = q[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        for c in data.contact[: data.ncon]:
            depth = max(0.0, -float(c.dist))
            if 0 not in (model.geom_bodyid[c.geom[0]], model.geom_bodyid[c.geom[1]]):
                bodies[t] = max(bodies[t], depth)
                continue
            deepest[t] = max(deepest[t], depth)
            geom = c.geom[1] if model.geom_bodyid[c.geom[0]] == 0 else c.geom[0]
            if model.geom_bodyid[geom] != support_body:
                other[t] = max(other[t], depth)
    return deepest, other, bodies


def validate_segment(robot: Robot, cfg: SynthConfig, sample: Sample, refs: References,
                     q: np.ndarray, raw_limit_violation: float) -> tuple[str | None, dict]:
    """The first failed rule (None if accepted) and the measured numbers.

    ``q`` is the final (T, nq) segment; hold and reverse only repeat its frames.
    """
    if not np.all(np.isfinite(q)):
        return "solver failed", {}
    kin = forward_kinematics(robot, q[:, 0:3], q[:, 3:7], q[:, robot.qpos_adr])
    sup = 0 if sample.support == "left" else 1
    d = balance_distance(cfg, refs, kin.com[:, :2])
    deepest, other, bodies = contact_depths(robot, q, sample.support)
    joints = q[:, robot.qpos_adr]
    excess = np.maximum(robot.joint_limits[:, 0] - joints, joints - robot.joint_limits[:, 1])
    speed = np.abs(np.diff(joints, axis=0)) * cfg.fps / robot.velocity_limit
    numbers = {
        "max_balance_m": float(d.max()),
        "support_drift_m": float(np.linalg.norm(kin.foot_pos[:, sup] - refs.support_pos,
                                                axis=-1).max()),
        "swing_error_m": float(np.linalg.norm(kin.foot_pos[-1, 1 - sup]
                                              - sample.swing_target_pos)),
        "floor_penetration_m": float(deepest.max()),
        "non_support_floor_m": float(other[refs.single].max(initial=0.0)),
        "self_penetration_m": float(bodies.max()),
        "speed_over_limit": float(speed.max()),
        "limit_violation_rad": max(raw_limit_violation, float(excess.max())),
    }
    if numbers["limit_violation_rad"] > cfg.limit_violation_rad:
        return "joint limits", numbers
    if numbers["speed_over_limit"] > cfg.velocity_scale:
        return "joint velocity", numbers
    if numbers["support_drift_m"] > cfg.drift_tolerance_m:
        return "support foot drift", numbers
    if numbers["swing_error_m"] > cfg.target_tolerance_m:
        return "swing target missed", numbers
    if numbers["max_balance_m"] > cfg.epsilon:
        return "balance", numbers
    if numbers["floor_penetration_m"] > cfg.floor_tolerance_m:
        return "floor penetration", numbers
    if numbers["non_support_floor_m"] > 0.001:
        return "body on floor", numbers
    if numbers["self_penetration_m"] > cfg.self_tolerance_m:
        return "self collision", numbers
    return None, numbers
