"""Unitree G1 constants: actuator groups, PD gains, default pose, variants.

Gains follow BeyondMimic/mjlab: kp = armature·ω², kd = 2ζ·armature·ω with ω = 2π·10 rad/s
and ζ = 2, armature the reflected rotor inertia of each motor's two-stage planetary gearbox.
Ankles and waist roll/pitch are driven by two 5020 motors through a linkage: twice the
armature, gains and effort of one motor.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

NATURAL_FREQ = 10.0 * 2.0 * math.pi
DAMPING_RATIO = 2.0


def reflected_inertia(
    rotor: tuple[float, float, float], gears: tuple[float, float, float]
) -> float:
    """Rotor inertia seen at the output of a two-stage planetary gearbox."""
    return rotor[0] * (gears[1] * gears[2]) ** 2 + rotor[1] * gears[2] ** 2 + rotor[2]


@dataclass(frozen=True)
class Motor:
    armature: float
    effort_limit: float  # N·m
    velocity_limit: float  # rad/s

    @property
    def kp(self) -> float:
        return self.armature * NATURAL_FREQ**2

    @property
    def kd(self) -> float:
        return 2.0 * DAMPING_RATIO * self.armature * NATURAL_FREQ

    def doubled(self) -> Motor:
        return Motor(2.0 * self.armature, 2.0 * self.effort_limit, self.velocity_limit)


M5020 = Motor(
    reflected_inertia((0.139e-4, 0.017e-4, 0.169e-4), (1, 1 + 46 / 18, 1 + 56 / 16)), 25.0, 37.0
)
M7520_14 = Motor(
    reflected_inertia((0.489e-4, 0.098e-4, 0.533e-4), (1, 4.5, 1 + 48 / 22)), 88.0, 32.0
)
M7520_22 = Motor(reflected_inertia((0.489e-4, 0.109e-4, 0.738e-4), (1, 4.5, 5)), 139.0, 20.0)
M4010 = Motor(reflected_inertia((0.068e-4, 0.0, 0.0), (1, 5, 5)), 5.0, 22.0)

# Joint-name pattern → motor, first match wins.
MOTOR_BY_JOINT: tuple[tuple[str, Motor], ...] = (
    (r".*_(elbow|shoulder_pitch|shoulder_roll|shoulder_yaw|wrist_roll)_joint", M5020),
    (r".*_(hip_pitch|hip_yaw)_joint|waist_yaw_joint", M7520_14),
    (r".*_(hip_roll|knee)_joint", M7520_22),
    (r".*_wrist_(pitch|yaw)_joint", M4010),
    (r"waist_(pitch|roll)_joint|.*_ankle_(pitch|roll)_joint", M5020.doubled()),
)

# Knees-bent standing pose (mjlab's G1 tracking keyframe); unnamed joints are 0.
DEFAULT_JOINT_POS: dict[str, float] = {
    r".*_hip_pitch_joint": -0.312,
    r".*_knee_joint": 0.669,
    r".*_ankle_pitch_joint": -0.363,
    r".*_elbow_joint": 0.6,
    r"left_shoulder_roll_joint": 0.2,
    r"right_shoulder_roll_joint": -0.2,
    r".*_shoulder_pitch_joint": 0.2,
}
DEFAULT_ROOT_HEIGHT = 0.76

# The share of each joint's range, about its middle, that the tasks treat as safe: the
# tracking task's joint-limit penalty starts beyond it, so the motions we generate stay
# inside it (a reference at the hard limit would be penalised for being tracked).
SOFT_LIMIT_FACTOR = 0.9
# How far past its hard limit a joint may go before the deployment guard stops the policy
# (bridge/controller.py); a training run can end its episodes at the same overrun
# (task.terminations.joint_overrun), so that what the guard stops counts as a failure there.
JOINT_GUARD_MARGIN_RAD = 0.05

FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
FOOT_SITES = ("left_foot", "right_foot")
ANCHOR_BODY = "torso_link"
FOOT_FRICTION = 0.6

# Joints the 23-DoF G1 lacks: waist roll/pitch and both wrist pitch/yaw.
LOCKED_IN_23DOF = (
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)


@dataclass(frozen=True)
class Variant:
    name: str
    xml_file: str  # inside the wbc-mjlab xmls folder
    num_dof: int


VARIANTS: dict[str, Variant] = {
    "g1_23dof": Variant("g1_23dof", "g1_23dof.xml", 23),
    "g1_29dof": Variant("g1_29dof", "g1.xml", 29),
}
DEFAULT_ROBOT = "g1_23dof"


def soft_limits(limits: np.ndarray, factor: float = SOFT_LIMIT_FACTOR) -> np.ndarray:
    """(J, 2) joint ranges shrunk to ``factor`` of their width about their middle."""
    mid = limits.mean(1)
    half = 0.5 * (limits[:, 1] - limits[:, 0]) * factor
    return np.stack([mid - half, mid + half], 1)


def motor_for(joint: str) -> Motor:
    for pattern, motor in MOTOR_BY_JOINT:
        if re.fullmatch(pattern, joint):
            return motor
    raise KeyError(f"no G1 motor is known for joint {joint!r}")


def default_position(joint: str) -> float:
    for pattern, value in DEFAULT_JOINT_POS.items():
        if re.fullmatch(pattern, joint):
            return value
    return 0.0


# Left-right mirror symmetry about the sagittal (x-z) plane. Left and right joints share
# their axis directions, so a pitch joint (axis y) keeps its angle under the mirror and a
# roll (axis x) or yaw (axis z) joint changes sign.
def mirror_name(name: str) -> str:
    """The name of the mirror twin: left_* ↔ right_*; unsided names are their own twin."""
    if name.startswith("left_"):
        return "right_" + name[len("left_"):]
    if name.startswith("right_"):
        return "left_" + name[len("right_"):]
    return name


def mirror_permutation(names: list[str] | tuple[str, ...]) -> list[int]:
    """Index of each name's twin in ``names`` (for joints, bodies, feet alike)."""
    index = {n: i for i, n in enumerate(names)}
    return [index[mirror_name(n)] for n in names]


def mirror_joint_sign(joint: str) -> float:
    """How the angle of ``joint``'s twin relates to its own under the mirror."""
    return -1.0 if ("_roll_" in joint or "_yaw_" in joint) else 1.0
