"""Feasibility filter: which frames of a retargeted clip the G1 cannot follow, and why.

Each rule is a per-frame boolean computed from the robot's own kinematics (MuJoCo geoms of
the scene model), not from the human. The clip is cut into its clean stretches (each at
least ``min_keep_s``);
the report names every rule that fired and the frame ranges it fired on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ams.robot import Robot
from ams.robot.dynamics import dynamic_report
from ams.robot.floor import FLOOR_TOLERANCE_M, collision_geoms, lowest_z


@dataclass(frozen=True)
class Rules:
    """Thresholds, in SI units; defaults follow the issue's quality targets."""

    limit_margin_rad: float = 0.01
    limit_hold_s: float = 0.5  # saturated at a limit for longer than this
    speed_factor: float = 1.0  # times the actuator velocity limit
    penetration_m: float = FLOOR_TOLERANCE_M
    contact_float_m: float = FLOOR_TOLERANCE_M  # a foot labelled in contact this close
    airborne_m: float = 0.05
    airborne_s: float = 0.6  # longer than a jump's flight
    root_low_ratio: float = 0.45  # of the default pelvis height
    body_ground_m: float = 0.02  # a non-foot geom this close to the floor
    upright_deg: float = 75.0  # lying, crawling, upside down; not bending to lift a box
    # The G1 collision primitives are inflated (hip capsule radius 6 cm, hand 3.5 cm), and
    # the IK keeps them apart only to first order: a few centimetres of overlap is a graze.
    self_penetration_m: float = 0.05
    tracking_m: float = 0.10  # hands and soles
    margin_frames: int = 2
    min_keep_s: float = 1.0
    # Balance: with a foot down, the centre of pressure that the motion's ground wrench
    # needs (inverse dynamics, ams.robot.dynamics) this far outside the soles in contact,
    # for longer than a jump's take-off or landing lasts (CMU 01_01: up to 0.28 s), means
    # leaning on something, climbing or being held. No foot down while the motion needs
    # ground force (not ballistic) counts as the same. Flights are the airborne rule's.
    cop_excursion_m: float = 0.05
    cop_hold_s: float = 0.5
    # A kept clip starts on a frame with a foot on the floor and a moderate root velocity,
    # so that reference state initialisation does not drop the robot mid-fall.
    start_speed_m_s: float = 1.5  # horizontal
    start_sink_m_s: float = 0.3  # downwards


@dataclass
class Measures:
    """Per-frame kinematic quantities the rules read (T frames)."""

    sole_z: np.ndarray  # (T, 2)
    lowest_foot: np.ndarray  # (T,) lowest point of any foot geom
    lowest_body: np.ndarray  # (T,) lowest point of any other collision geom
    tilt_deg: np.ndarray  # (T,) torso z-axis from vertical
    pelvis_z: np.ndarray
    self_depth: np.ndarray  # (T,) deepest new self-contact
    ee_error: np.ndarray  # (T, 4) left/right wrist, left/right sole
    # (T,) required CoP outside the soles labelled in contact (inf: ground force needed
    # with no foot down; NaN: the motion needs no ground force), and the root's velocity.
    cop_excursion: np.ndarray | None = None
    root_vel: np.ndarray | None = None  # (T, 3)


@dataclass
class Report:
    """What the filter decided for one clip: the clean segments kept and the rules fired."""

    frames: int
    segments: list[tuple[int, int]]  # [start, stop) runs kept, each at least min_keep_s
    fired: dict[str, list[tuple[int, int]]] = field(default_factory=dict)

    @property
    def kept(self) -> int:
        return sum(b - a for a, b in self.segments)

    @property
    def kept_mask(self) -> np.ndarray:
        mask = np.zeros(self.frames, dtype=bool)
        for a, b in self.segments:
            mask[a:b] = True
        return mask

    @property
    def status(self) -> str:
        if self.kept == 0:
            return "rejected"
        return "ok" if self.kept == self.frames else "trimmed"

    def reason(self) -> str:
        if not self.fired:
            return "ok"
        parts = [f"{rule} ({_ranges(spans)})" for rule, spans in self.fired.items()]
        return f"{self.status}: " + "; ".join(parts)

    def to_json(self) -> dict:
        return {"frames": self.frames, "segments": [list(s) for s in self.segments],
                "status": self.status,
                "fired": {k: [list(s) for s in v] for k, v in self.fired.items()}}


def _ranges(spans: list[tuple[int, int]], most: int = 3) -> str:
    text = ", ".join(f"{a}-{b - 1}" if b - a > 1 else str(a) for a, b in spans[:most])
    return text + (f" +{len(spans) - most} more" if len(spans) > most else "")


def spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _long_runs(mask: np.ndarray, frames: int) -> np.ndarray:
    out = np.zeros_like(mask)
    for a, b in spans(mask):
        if b - a > frames:
            out[a:b] = True
    return out


def measure(robot: Robot, model: mujoco.MjModel, qpos: np.ndarray,
            ee_targets: np.ndarray, contacts: np.ndarray | None = None,
            fps: float | None = None) -> Measures:
    """Kinematics of every frame on ``model`` (the robot scene with the IK's wrist sites);
    with ``contacts`` and ``fps`` also the balance the motion needs (the robot's own model)."""
    data = mujoco.MjData(model)
    geoms = collision_geoms(model)
    foot = np.array([model.geom(g).name.split("_")[1].startswith("foot") for g in geoms])
    # Each sole's height is its lowest collision point, as the clip check's floor rule
    # (ams.robot.floor) measures it, so a kept frame never fails `ams motion check`.
    sides = [foot & np.array([model.geom(g).name.startswith(side) for g in geoms])
             for side in ("left", "right")]
    floor = model.geom("floor").id
    soles = [model.site(s).id for s in robot.foot_sites]
    wrists = [model.site("ams_left_wrist").id, model.site("ams_right_wrist").id]
    torso = model.body("torso_link").id
    # Self-contacts present in the default pose are part of the model, not of the motion.
    data.qpos[:] = qpos[0]
    data.qpos[7:] = 0.0
    base_pairs = _self_pairs(model, data, floor, -np.inf)
    frames = len(qpos)
    out = Measures(np.empty((frames, 2)), np.empty(frames), np.empty(frames),
                   np.empty(frames), qpos[:, 2].copy(), np.zeros(frames), np.empty((frames, 4)))
    for t in range(frames):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        low = lowest_z(model, geoms, data.geom_xpos[geoms, 2], data.geom_xmat[geoms, 8])
        out.lowest_foot[t] = low[foot].min()
        out.lowest_body[t] = low[~foot].min()
        out.sole_z[t] = [low[side].min() for side in sides]
        out.tilt_deg[t] = np.degrees(np.arccos(np.clip(data.xmat[torso, 8], -1.0, 1.0)))
        ee = np.concatenate([data.site_xpos[wrists], data.site_xpos[soles]])
        out.ee_error[t] = np.linalg.norm(ee - ee_targets[t], axis=-1)
        mujoco.mj_collision(model, data)
        depths = [-data.contact[i].dist for i in range(data.ncon)
                  if floor not in data.contact[i].geom
                  and tuple(sorted(data.contact[i].geom)) not in base_pairs]
        out.self_depth[t] = max(depths, default=0.0)
    if contacts is not None and fps is not None and frames > 2:
        report = dynamic_report(robot, qpos[:, :3], qpos[:, 3:7], qpos[:, robot.qpos_adr],
                                contacts, fps)
        out.cop_excursion = report.excursion_m
        out.root_vel = np.gradient(qpos[:, :3], 1.0 / fps, axis=0)
    return out


def _self_pairs(model: mujoco.MjModel, data: mujoco.MjData, floor: int,
                depth: float) -> set[tuple[int, int]]:
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    return {tuple(sorted(data.contact[i].geom)) for i in range(data.ncon)
            if floor not in data.contact[i].geom and -data.contact[i].dist > depth}


def evaluate(robot: Robot, joint_pos: np.ndarray, joint_vel: np.ndarray, contacts: np.ndarray,
             m: Measures, fps: float, rules: Rules | None = None) -> Report:
    """Apply every rule; keep every clean stretch of at least ``min_keep_s``."""
    rules = rules or Rules()
    low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    at_limit = (joint_pos < low + rules.limit_margin_rad) | (joint_pos > high -
                                                             rules.limit_margin_rad)
    hold = int(round(rules.limit_hold_s * fps))
    saturated = np.zeros(len(joint_pos), dtype=bool)
    for j in range(joint_pos.shape[1]):
        saturated |= _long_runs(at_limit[:, j], hold)
    airborne = _long_runs(m.sole_z.min(axis=1) > rules.airborne_m,
                          int(round(rules.airborne_s * fps)))
    floating = (contacts & (m.sole_z > rules.contact_float_m)).any(axis=1)
    checks = {
        "joint_limit_saturated": saturated,
        "joint_speed": (np.abs(joint_vel) > rules.speed_factor * robot.velocity_limit).any(1),
        "ground_penetration": np.minimum(m.lowest_foot, m.lowest_body) < -rules.penetration_m,
        "floating_contact_foot": floating,
        "airborne_too_long": airborne,
        "root_too_low": m.pelvis_z < rules.root_low_ratio * robot.default_root_pos[2],
        "body_on_ground": m.lowest_body < rules.body_ground_m,
        "not_upright": m.tilt_deg > rules.upright_deg,
        "self_penetration": m.self_depth > rules.self_penetration_m,
        "tracking_error": (m.ee_error > rules.tracking_m).any(axis=1),
    }
    if m.cop_excursion is not None:
        # With a foot down: the centre of pressure too far outside the soles. With none
        # down while the motion is not a flight (the excursion is infinite there): standing
        # on something above our floor, a step or a bar (CMU 01_03: 1.6 s with both soles
        # 3-15 cm up while the pelvis stays level).
        unsupported = np.nan_to_num(m.cop_excursion, nan=0.0) > rules.cop_excursion_m
        checks["unsupported_balance"] = _long_runs(unsupported,
                                                   int(round(rules.cop_hold_s * fps)))
    fired = {name: spans(mask) for name, mask in checks.items() if mask.any()}
    bad = np.zeros(len(joint_pos), dtype=bool)
    for mask in checks.values():
        bad |= mask
    grown = bad.copy()
    for shift in range(1, rules.margin_frames + 1):
        grown[shift:] |= bad[:-shift]
        grown[:-shift] |= bad[shift:]
    shortest = max(rules.min_keep_s * fps, 2)
    startable = _startable(contacts, m, rules)
    kept, late = [], np.zeros(len(joint_pos), dtype=bool)
    for a, b in spans(~grown):
        first = a + int(np.argmax(startable[a:b])) if startable[a:b].any() else b
        late[a:first] = True
        if b - first >= shortest:
            kept.append((first, b))
    if late.any():
        fired["unsupported_start"] = spans(late)
    return Report(len(joint_pos), kept, fired)


def _startable(contacts: np.ndarray, m: Measures, rules: Rules) -> np.ndarray:
    """Frames a clip may start on: a foot labelled down and on the floor, the root neither
    fast nor sinking."""
    down = np.asarray((contacts & (m.sole_z <= rules.contact_float_m)).any(axis=1))
    if m.root_vel is None:
        return down
    calm = (np.linalg.norm(m.root_vel[:, :2], axis=1) <= rules.start_speed_m_s) & (
        m.root_vel[:, 2] >= -rules.start_sink_m_s)
    return down & calm
