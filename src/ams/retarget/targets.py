"""Human keypoints → G1-sized IK targets: per-limb scaling, body frames, floor and contacts.

Every number here comes from the two skeletons or the data: segment ratios from the human's
median segment lengths and the G1's zero pose, the floor from the lowest foot in contact on
each frame, the neutral foot pitch from the frames in contact. Nothing is a tuned offset.
The pelvis keypoint is the hips' midpoint on both skeletons and the hips are placed rigidly
in the pelvis frame, because datasets disagree on where their root joint sits.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d

from ams.errors import ClipError
from ams.retarget.skeletons import KEYPOINT_PARENTS, KEYPOINTS

# Robot point for each keypoint: ("body" | "site", name). The toe has no G1 counterpart: it
# only gives the foot's heading and pitch, so its segment keeps the human length.
ROBOT_POINTS: dict[str, tuple[str, str]] = {
    "left_hip": ("body", "left_hip_roll_link"), "left_knee": ("body", "left_knee_link"),
    "left_ankle": ("body", "left_ankle_roll_link"),
    "right_hip": ("body", "right_hip_roll_link"), "right_knee": ("body", "right_knee_link"),
    "right_ankle": ("body", "right_ankle_roll_link"),
    "chest": ("site", "ams_chest"), "head": ("site", "ams_head"),
    "left_shoulder": ("body", "left_shoulder_roll_link"),
    "left_elbow": ("body", "left_elbow_link"),
    "left_wrist": ("site", "ams_left_wrist"),
    "right_shoulder": ("body", "right_shoulder_roll_link"),
    "right_elbow": ("body", "right_elbow_link"),
    "right_wrist": ("site", "ams_right_wrist"),
}
FEET = ("left", "right")
CONTACT_HEIGHT_M = 0.05  # sole above the local floor, in G1 scale
CONTACT_SPEED_M_S = 0.4  # planar ankle speed, in G1 scale
K = {name: i for i, name in enumerate(KEYPOINTS)}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def frame_from_axes(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) with y along ``left`` and z the part of ``up`` ⟂ to it."""
    y = _unit(left)
    z = _unit(up - np.sum(up * y, axis=-1, keepdims=True) * y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def body_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis and torso orientations (T, 3, 3) from hips, shoulders and the trunk line."""
    trunk = points[:, K["chest"]] - points[:, K["pelvis"]]
    pelvis = frame_from_axes(points[:, K["left_hip"]] - points[:, K["right_hip"]], trunk)
    torso = frame_from_axes(points[:, K["left_shoulder"]] - points[:, K["right_shoulder"]],
                            trunk)
    return pelvis, torso


def foot_frames(heading: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Foot orientations (T, 3, 3) from a heading vector's yaw and a pitch (no roll)."""
    yaw = np.arctan2(heading[:, 1], heading[:, 0])
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    zero, one = np.zeros_like(yaw), np.ones_like(yaw)
    rz = np.stack([np.stack([cy, -sy, zero], -1), np.stack([sy, cy, zero], -1),
                   np.stack([zero, zero, one], -1)], -2)
    ry = np.stack([np.stack([cp, zero, sp], -1), np.stack([zero, one, zero], -1),
                   np.stack([-sp, zero, cp], -1)], -2)
    return rz @ ry


@dataclass
class RobotSkeleton:
    """The G1's keypoints in its zero pose: segment lengths and rest frames for the targets."""

    points: np.ndarray  # (K, 3); pelvis = hips' midpoint; the toe is the ankle moved forward
    pelvis_offset: np.ndarray  # pelvis body from the hips' midpoint, in the pelvis frame
    hip_offsets: np.ndarray  # (2, 3) each hip from the midpoint, in the pelvis frame
    sole_offset: np.ndarray  # sole site relative to the ankle body, in the foot frame
    toe_length: float  # foot geoms' reach ahead of / behind the sole site, metres
    heel_length: float
    pelvis_rest: np.ndarray  # (3, 3) pelvis body orientation relative to its keypoint frame
    torso_rest: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> RobotSkeleton:
        data = mujoco.MjData(model)
        data.qpos[:] = 0.0
        data.qpos[3] = 1.0
        mujoco.mj_kinematics(model, data)
        points = np.zeros((len(KEYPOINTS), 3))
        for name, (kind, target) in ROBOT_POINTS.items():
            points[K[name]] = (data.xpos[model.body(target).id] if kind == "body"
                               else data.site_xpos[model.site(target).id])
        sole = data.site_xpos[model.site("left_foot").id]
        ankle = data.xpos[model.body("left_ankle_roll_link").id]
        for side in FEET:
            points[K[f"{side}_toe"]] = points[K[f"{side}_ankle"]] + [0.1, 0.0, 0.0]
        site = model.site("left_foot").id
        reach = []
        for g in range(model.ngeom):
            if model.geom_bodyid[g] == model.body("left_ankle_roll_link").id and \
                    model.geom(g).name.endswith("_collision"):
                axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
                for end in (data.geom_xpos[g] + axis, data.geom_xpos[g] - axis):
                    reach.append(end[0] - data.site_xpos[site][0])
        points[K["pelvis"]] = 0.5 * (points[K["left_hip"]] + points[K["right_hip"]])
        pelvis, torso = body_frames(points[None])
        to_pelvis = pelvis[0].T
        body_offset = to_pelvis @ (data.xpos[model.body("pelvis").id] - points[K["pelvis"]])
        hips = np.stack([to_pelvis @ (points[K[f"{side}_hip"]] - points[K["pelvis"]])
                         for side in FEET])
        pelvis_body = data.xmat[model.body("pelvis").id].reshape(3, 3)
        torso_body = data.xmat[model.body("torso_link").id].reshape(3, 3)
        return cls(points, body_offset, hips, sole - ankle, max(reach), -min(reach),
                   pelvis[0].T @ pelvis_body, torso[0].T @ torso_body)


@dataclass
class Targets:
    """Per-frame IK targets on the G1 scale, floor at z = 0."""

    points: np.ndarray  # (T, K, 3) scaled keypoints
    pelvis_pos: np.ndarray  # (T, 3) pelvis body
    pelvis_rot: np.ndarray  # (T, 3, 3)
    torso_rot: np.ndarray
    foot_pos: np.ndarray  # (T, 2, 3) sole targets
    foot_rot: np.ndarray  # (T, 2, 3, 3)
    contacts: np.ndarray  # (T, 2) bool [left, right]

    @property
    def frames(self) -> int:
        return int(self.points.shape[0])


def segment_lengths(human: np.ndarray) -> np.ndarray:
    """Median length of each keypoint's segment to its parent, (K-1,) in ``KEYPOINTS[1:]``."""
    parents = [K[p] for p in list(KEYPOINT_PARENTS.values())[1:] if p is not None]
    return np.median(np.linalg.norm(human[:, 1:] - human[:, parents], axis=-1), axis=0)


def body_scale(human: np.ndarray, robot: RobotSkeleton,
               lengths: np.ndarray | None = None) -> float:
    """The G1's leg length over the human's: how much the root's path is scaled."""
    lengths = segment_lengths(human) if lengths is None else lengths
    leg = sum(np.linalg.norm(robot.points[K[a]] - robot.points[K[b]])
              for a, b in (("left_hip", "left_knee"), ("left_knee", "left_ankle")))
    human_leg = lengths[K["left_knee"] - 1] + lengths[K["left_ankle"] - 1]
    return float(leg / max(human_leg, 1e-6))


def scale_to_robot(human: np.ndarray, robot: RobotSkeleton,
                   lengths: np.ndarray | None = None) -> np.ndarray:
    """Rebuild each segment with the G1's length and the human's direction (per-limb)."""
    lengths = segment_lengths(human) if lengths is None else lengths
    out = np.empty_like(human)
    out[:, 0] = human[:, 0] * body_scale(human, robot, lengths)
    # The hips are rigid in the pelvis: place them with the G1's offsets, not per segment.
    pelvis_frame = body_frames(human)[0]
    for f, side in enumerate(FEET):
        out[:, K[f"{side}_hip"]] = out[:, 0] + pelvis_frame @ robot.hip_offsets[f]
    for name, parent in list(KEYPOINT_PARENTS.items())[1:]:
        if name.endswith("_hip") or parent is None:
            continue
        k, p = K[name], K[parent]
        target_len = (lengths[k - 1] if name.endswith("_toe")
                      else np.linalg.norm(robot.points[k] - robot.points[p]))
        out[:, k] = out[:, p] + (human[:, k] - human[:, p]) * (
            target_len / max(lengths[k - 1], 1e-6))
    return out


def _fill_gaps(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` over frames where ``known`` is False."""
    frames = np.arange(len(values))
    return np.interp(frames, frames[known], values[known])


CONTACT_EASE_S = 0.04  # σ of the ease between a held and a free foot


def build_targets(human: np.ndarray, robot: RobotSkeleton, fps: float,
                  lengths: np.ndarray | None = None, hip_centred: bool = False) -> Targets:
    """IK targets from human keypoints (T, K, 3) in metres, Z-up, any floor height.

    ``lengths`` fixes the human's segment lengths (a stream calibrates them once);
    otherwise they are the clip's medians. Hip-centred sources (MediaPipe world landmarks)
    cannot show a jump or where the floor is, so there the lower foot is always down.
    """
    if not np.all(np.isfinite(human)):
        raise ClipError("keypoints have NaN or infinite values")
    points = scale_to_robot(human, robot, lengths)
    pelvis_rot, torso_rot = body_frames(points)
    pelvis_pos = points[:, K["pelvis"]] + pelvis_rot @ robot.pelvis_offset
    pelvis_rot = pelvis_rot @ robot.pelvis_rest
    torso_rot = torso_rot @ robot.torso_rest
    ankles = points[:, [K["left_ankle"], K["right_ankle"]]]
    toes = points[:, [K["left_toe"], K["right_toe"]]]
    heading = toes - ankles
    pitch = np.arctan2(-heading[..., 2], np.linalg.norm(heading[..., :2], axis=-1))
    # Heights of a flat sole under each ankle, then contact: low and slow.
    sole_z = ankles[..., 2] + robot.sole_offset[2]
    floor = np.percentile(sole_z.min(axis=1), 5)
    speed = np.linalg.norm(np.gradient(ankles[..., :2], 1.0 / fps, axis=0), axis=-1)
    if hip_centred:
        contacts = sole_z - sole_z.min(axis=1, keepdims=True) < CONTACT_HEIGHT_M
    else:
        contacts = (sole_z - floor < CONTACT_HEIGHT_M) & (speed < CONTACT_SPEED_M_S)
    # Lowest contact foot on the floor, per frame; frames without contact interpolate.
    # Without any contact (hanging, an upside-down clip) the clip-wide floor stands in.
    lowest = np.where(contacts, sole_z, np.inf).min(axis=1)
    known = contacts.any(axis=1)
    offset = _fill_gaps(lowest, known) if known.any() else np.full(len(points), floor)
    offset = gaussian_filter1d(offset, sigma=max(fps * 0.02, 0.5), mode="nearest")
    lift = np.stack([np.zeros_like(offset), np.zeros_like(offset), offset], axis=-1)
    points = points - lift[:, None]
    pelvis_pos = pelvis_pos - lift
    neutral = np.array([np.median(pitch[contacts[:, f], f]) if contacts[:, f].any() else
                        np.median(pitch[:, f]) for f in range(2)])
    foot_pos = np.empty((len(points), 2, 3))
    foot_rot = np.empty((len(points), 2, 3, 3))
    # How much each foot is held flat on the floor: 1 in contact, easing to 0 over a few
    # frames around lift-off and touch-down. A hard 0/1 snapped the sole's height and pitch
    # in one frame, and the IK passed the jump on to the whole body.
    held = np.clip(gaussian_filter1d(contacts.astype(float), sigma=CONTACT_EASE_S * fps,
                                     axis=0, mode="nearest") * 2.0, 0.0, 1.0)
    held = np.where(contacts, 1.0, held)
    for f, side in enumerate(FEET):
        flat = (1.0 - held[:, f]) * (pitch[:, f] - neutral[f])
        foot_rot[:, f] = foot_frames(heading[:, f], flat)
        foot_pos[:, f] = points[:, K[f"{side}_ankle"]] + foot_rot[:, f] @ robot.sole_offset
        foot_pos[:, f, 2] *= 1.0 - held[:, f]  # flat on the floor while in contact
        # A pitched foot in the air: lift it so its toe or heel stays above the floor.
        reach = np.where(flat > 0, robot.toe_length, robot.heel_length) * np.sin(np.abs(flat))
        foot_pos[:, f, 2] = np.maximum(foot_pos[:, f, 2], reach)
    foot_pos[..., 2] = np.maximum(foot_pos[..., 2], 0.0)
    return Targets(points, pelvis_pos, pelvis_rot, torso_rot, foot_pos, foot_rot, contacts)
