"""Acceptance on the MuJoCo model itself: balance, dynamics, floor, joint limits, drift,
target.

The CoM comes from ``forward_kinematics`` (MuJoCo's subtree CoM), floor contacts from
``mj_collision`` and the required ground wrench from ``mj_inverse`` of the whole clip
(ams.robot.dynamics), all independent of the optimiser's residual code, which uses a
cart-table model of the centre of pressure.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ams.robot import Robot
from ams.robot.dynamics import dynamic_report, foot_poses
from ams.robot.g1 import FOOT_FRICTION
from ams.robot.kinematics import forward_kinematics
from ams.robot.support import support_distance
from ams.synth.config import SynthConfig
from ams.synth.limits import generator_limits
from ams.synth.references import References
from ams.synth.sampling import Sample

REASONS = ("solver failed", "joint limits", "support foot drift", "swing target missed",
           "balance", "centre of pressure", "friction", "airborne", "floor penetration",
           "body on floor", "self collision", "joint velocity")


def segment_contacts(refs: References, support: str) -> np.ndarray:
    """(T, 2) [left, right] feet on the floor over the init→target segment."""
    sup = 0 if support == "left" else 1
    contacts = np.ones((len(refs.single), 2), dtype=bool)
    contacts[refs.single, 1 - sup] = False
    return contacts


def layout(cfg: SynthConfig, segment: np.ndarray) -> np.ndarray:
    """The clip's frames from its segment's: init → target, hold, then reversed."""
    parts = [segment]
    if cfg.hold_frames > 0:
        parts.append(np.repeat(segment[-1:], cfg.hold_frames, axis=0))
    if cfg.reverse:
        parts.append(segment[::-1])
    return np.concatenate(parts)


def dynamic_numbers(robot: Robot, cfg: SynthConfig, q: np.ndarray, contacts: np.ndarray
                    ) -> dict[str, float]:
    """What the floor must do for the whole clip (segment laid out): the required centre
    of pressure's largest distance outside the soles in contact, the friction it needs,
    and the frames that need no ground force at all."""
    full_q, full_c = layout(cfg, q), layout(cfg, contacts)
    report = dynamic_report(robot, full_q[:, 0:3], full_q[:, 3:7], full_q[:, robot.qpos_adr],
                            full_c, cfg.fps)
    ratio = report.friction_ratio
    return {"cop_excursion_m": float(np.nanmax(report.excursion_m, initial=0.0)),
            "friction_ratio": float(np.nanmax(ratio, initial=0.0)),
            "airborne_frames": int(report.airborne.sum())}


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
    contacts = segment_contacts(refs, sample.support)
    feet_pos, feet_mat = foot_poses(robot, kin)
    d = support_distance(robot, kin.com[:, :2], feet_pos, feet_mat, contacts)
    deepest, other, bodies = contact_depths(robot, q, sample.support)
    joints = q[:, robot.qpos_adr]
    low, high = generator_limits(robot, cfg).T
    excess = np.maximum(low - joints, joints - high)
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
        **dynamic_numbers(robot, cfg, q, contacts),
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
    if numbers["airborne_frames"] > 0:
        return "airborne", numbers
    if numbers["cop_excursion_m"] > cfg.cop_tolerance_m:
        return "centre of pressure", numbers
    if numbers["friction_ratio"] > FOOT_FRICTION:
        return "friction", numbers
    if numbers["floor_penetration_m"] > cfg.floor_tolerance_m:
        return "floor penetration", numbers
    if numbers["non_support_floor_m"] > 0.001:
        return "body on floor", numbers
    if numbers["self_penetration_m"] > cfg.self_tolerance_m:
        return "self collision", numbers
    return None, numbers
