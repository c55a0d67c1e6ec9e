"""Human skeletons mapped onto the keypoints the G1 is retargeted to.

A map names, for each keypoint, the source joint at that place. CMU (31 joints) and LAFAN1
(22 joints) are built in; any other skeleton is a small JSON file of the same shape
(``{"name": ..., "joints": {"pelvis": "Hips", ...}}``), so no code changes per dataset.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ams.errors import AmsError

# Keypoints in tree order: each one's parent comes before it. Used for per-limb scaling.
KEYPOINT_PARENTS: dict[str, str | None] = {
    "pelvis": None,
    "left_hip": "pelvis", "left_knee": "left_hip", "left_ankle": "left_knee",
    "left_toe": "left_ankle",
    "right_hip": "pelvis", "right_knee": "right_hip", "right_ankle": "right_knee",
    "right_toe": "right_ankle",
    "chest": "pelvis", "head": "chest",
    "left_shoulder": "chest", "left_elbow": "left_shoulder", "left_wrist": "left_elbow",
    "right_shoulder": "chest", "right_elbow": "right_shoulder", "right_wrist": "right_elbow",
}
KEYPOINTS = tuple(KEYPOINT_PARENTS)
# The pelvis is the hips' midpoint and the chest the shoulders' midpoint on both skeletons
# (skeletons disagree on where their root joint sits), so no map needs to name them.
DERIVED = {"pelvis": ("left_hip", "right_hip"), "chest": ("left_shoulder", "right_shoulder")}
MAPPED = tuple(k for k in KEYPOINTS if k not in DERIVED)


@dataclass(frozen=True)
class SkeletonMap:
    """Keypoint → source joint name for one skeleton family."""

    name: str
    joints: dict[str, str]

    def missing(self, names: list[str]) -> list[str]:
        return [self.joints[k] for k in MAPPED if self.joints[k] not in names]

    def keypoints(self, positions: np.ndarray, names: list[str]) -> np.ndarray:
        """(T, K, 3) keypoints in ``KEYPOINTS`` order from (T, J, 3) named joint positions."""
        out = np.empty(positions.shape[:1] + (len(KEYPOINTS), 3))
        for key in MAPPED:
            out[:, KEYPOINTS.index(key)] = positions[:, names.index(self.joints[key])]
        for key, (a, b) in DERIVED.items():
            out[:, KEYPOINTS.index(key)] = 0.5 * (out[:, KEYPOINTS.index(a)]
                                                  + out[:, KEYPOINTS.index(b)])
        return out


CMU_31 = SkeletonMap("cmu", {
    "pelvis": "Hips",
    "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
    "left_toe": "LeftToeBase",
    "right_hip": "RightUpLeg", "right_knee": "RightLeg", "right_ankle": "RightFoot",
    "right_toe": "RightToeBase",
    "head": "Head",
    "left_shoulder": "LeftArm", "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
    "right_shoulder": "RightArm", "right_elbow": "RightForeArm", "right_wrist": "RightHand",
})

LAFAN1_22 = SkeletonMap("lafan1", {
    "pelvis": "Hips",
    "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
    "left_toe": "LeftToe",
    "right_hip": "RightUpLeg", "right_knee": "RightLeg", "right_ankle": "RightFoot",
    "right_toe": "RightToe",
    "head": "Head",
    "left_shoulder": "LeftArm", "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
    "right_shoulder": "RightArm", "right_elbow": "RightForeArm", "right_wrist": "RightHand",
})

# SMPL-H joints in the PHC/InterMimic order (AMASS after the body model, OMOMO demos).
SMPLH_52 = SkeletonMap("smplh", {
    "pelvis": "Pelvis",
    "left_hip": "L_Hip", "left_knee": "L_Knee", "left_ankle": "L_Ankle", "left_toe": "L_Toe",
    "right_hip": "R_Hip", "right_knee": "R_Knee", "right_ankle": "R_Ankle", "right_toe": "R_Toe",
    "head": "Head",
    "left_shoulder": "L_Shoulder", "left_elbow": "L_Elbow", "left_wrist": "L_Wrist",
    "right_shoulder": "R_Shoulder", "right_elbow": "R_Elbow", "right_wrist": "R_Wrist",
})
_FINGERS = [f"{f}{i}" for f in ("Index", "Middle", "Pinky", "Ring", "Thumb") for i in (1, 2, 3)]
SMPLH_JOINT_NAMES = [
    "Pelvis", "L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe",
    "Torso", "Spine", "Chest", "Neck", "Head",
    *[f"{side}_{joint}" for side in ("L", "R")
      for joint in ("Thorax", "Shoulder", "Elbow", "Wrist", *_FINGERS)],
]
# holosoma-retargeting's MoCap .npy layout (53 joints, CMU-style names, Z-up).
_HAND = [f"{f}{i}" for f in ("Thumb", "Index", "Middle", "Ring", "Pinky") for i in (1, 2, 3)]
HOLOSOMA_MOCAP_JOINT_NAMES = (
    ["Hips", "Spine", "Spine1", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
     "LeftHand", *[f"LeftHand{h}" for h in _HAND], "RightShoulder", "RightArm",
     "RightForeArm", "RightHand", *[f"RightHand{h}" for h in _HAND], "LeftUpLeg", "LeftLeg",
     "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
     "LeftFootMod", "RightFootMod"])

# Native SMPL/SMPL-H/SMPL-X body joint names (AMASS through the user's body model).
SMPL_22 = SkeletonMap("smpl", {
    "pelvis": "pelvis",
    "left_hip": "left_hip", "left_knee": "left_knee", "left_ankle": "left_ankle",
    "left_toe": "left_foot",
    "right_hip": "right_hip", "right_knee": "right_knee", "right_ankle": "right_ankle",
    "right_toe": "right_foot",
    "head": "head",
    "left_shoulder": "left_shoulder", "left_elbow": "left_elbow", "left_wrist": "left_wrist",
    "right_shoulder": "right_shoulder", "right_elbow": "right_elbow",
    "right_wrist": "right_wrist",
})

BUILTIN = (CMU_31, LAFAN1_22, SMPLH_52, SMPL_22)


def load_map(path: str | Path, partial: bool = False) -> SkeletonMap:
    """A skeleton map from a JSON config; it must name a joint for every keypoint unless
    ``partial`` (BVH: what it names overrides or completes the automatic mapping)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        joints = {str(k): str(v) for k, v in data["joints"].items()}
    except (OSError, ValueError, KeyError, AttributeError) as exc:
        raise AmsError(f"{path}: not a skeleton map ({type(exc).__name__}: {exc})") from None
    unknown = [k for k in joints if k not in KEYPOINTS]
    if unknown:
        raise AmsError(f"{path}: unknown keypoints {', '.join(unknown)} (keypoints: "
                       f"{', '.join(MAPPED)})")
    absent = [k for k in MAPPED if k not in joints]
    if absent and not partial:
        raise AmsError(f"{path}: skeleton map lacks keypoints {', '.join(absent)}")
    return SkeletonMap(str(data.get("name", path.stem)), joints)


def builtin_map(names: list[str]) -> SkeletonMap | None:
    """The built-in map whose joints the file has, if any."""
    return next((s for s in BUILTIN if not s.missing(names)), None)


def detect_map(names: list[str], origin: str) -> SkeletonMap:
    """The built-in map whose joints the file has, or an error naming what is missing."""
    for skeleton in BUILTIN:
        if not skeleton.missing(names):
            return skeleton
    best = min(BUILTIN, key=lambda s: len(s.missing(names)))
    raise AmsError(f"{origin}: unknown skeleton (closest {best.name} lacks "
                   f"{', '.join(best.missing(names))}); pass a map with --skeleton FILE.json")
