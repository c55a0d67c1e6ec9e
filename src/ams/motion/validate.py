"""Clip validation: every rule a downstream stage relies on, reported as readable problems."""

from __future__ import annotations

import numpy as np

from ams.errors import AmsError
from ams.motion.clip import SOURCES, SUPPORT_FEET, Clip
from ams.robot import VARIANTS, load_robot
from ams.robot.floor import floor_problems
from ams.robot.kinematics import forward_kinematics

FK_TOLERANCE_M = 1e-3
QUAT_NORM_TOLERANCE = 1e-3
JOINT_LIMIT_TOLERANCE_RAD = 1e-3


def _shape_problems(clip: Clip, num_joints: int, num_bodies: int) -> list[str]:
    frames = clip.joint_pos.shape[0] if clip.joint_pos.ndim >= 1 else 0
    expected = {
        "joint_pos": (frames, num_joints), "joint_vel": (frames, num_joints),
        "body_pos_w": (frames, num_bodies, 3), "body_quat_w": (frames, num_bodies, 4),
        "body_lin_vel_w": (frames, num_bodies, 3), "body_ang_vel_w": (frames, num_bodies, 3),
        "contacts": (frames, 2),
    }
    problems = []
    if frames < 2:
        problems.append(f"needs at least 2 frames, has {frames}")
    for key, shape in expected.items():
        value = getattr(clip, key)
        if value.shape != shape:
            problems.append(f"{key} has shape {value.shape}, expected {shape}")
        elif key == "contacts":
            if value.dtype != np.bool_:
                problems.append(f"contacts has dtype {value.dtype}, expected bool")
        elif not np.issubdtype(value.dtype, np.floating):
            problems.append(f"{key} has dtype {value.dtype}, expected float")
        elif not np.all(np.isfinite(value)):
            problems.append(f"{key} has NaN or infinite values")
    return problems


def check_clip(clip: Clip) -> list[str]:
    """Problems with ``clip``; an empty list means it is valid."""
    if clip.robot not in VARIANTS:
        return [f"unknown robot {clip.robot!r}"]
    robot = load_robot(clip.robot)
    problems = []
    if not (np.isfinite(clip.fps) and clip.fps > 0):
        problems.append(f"fps must be positive, got {clip.fps}")
    if clip.source not in SOURCES:
        problems.append(f"source must be one of {', '.join(SOURCES)}, got {clip.source!r}")
    if clip.support_foot not in (None, *SUPPORT_FEET):
        problems.append(f"support_foot must be left or right, got {clip.support_foot!r}")
    unknown = [n for n in clip.joint_names if n not in robot.joint_names]
    if unknown:
        problems.append(f"joint names unknown to {robot.name}: {', '.join(unknown)}")
    elif clip.joint_names != robot.joint_names:
        problems.append(f"joint_names are not in {robot.name}'s action order")
    if clip.body_names != robot.body_names:
        problems.append(f"body_names differ from {robot.name}'s bodies (pelvis first)")
    problems += _shape_problems(clip, len(clip.joint_names), len(clip.body_names))
    if problems:
        return problems

    norms = np.linalg.norm(clip.body_quat_w, axis=-1)
    if np.max(np.abs(norms - 1.0)) > QUAT_NORM_TOLERANCE:
        problems.append(f"body quaternions are not unit (max |norm-1| "
                        f"{np.max(np.abs(norms - 1.0)):.3g})")
    low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    excess = np.maximum(low - clip.joint_pos, clip.joint_pos - high)
    worst = int(np.argmax(excess.max(axis=0)))
    if excess[:, worst].max() > JOINT_LIMIT_TOLERANCE_RAD:
        frames = np.flatnonzero(excess.max(axis=1) > JOINT_LIMIT_TOLERANCE_RAD)
        problems.append(f"joint limits exceeded on {len(frames)} frames (worst "
                        f"{robot.joint_names[worst]} by {excess[:, worst].max():.3f} rad, "
                        f"first frame {frames[0]})")
    if problems:
        return problems
    kin = forward_kinematics(robot, clip.root_pos, clip.root_quat, clip.joint_pos)
    error = np.linalg.norm(kin.body_pos - clip.body_pos_w, axis=-1)
    if error.max() > FK_TOLERANCE_M:
        t, b = np.unravel_index(np.argmax(error), error.shape)
        problems.append(f"body positions disagree with FK by {error.max() * 1000:.1f} mm "
                        f"({robot.body_names[b]}, frame {t})")
        return problems
    return floor_problems(robot, clip.body_pos_w, clip.body_quat_w, clip.contacts)


def require_valid(clip: Clip, origin: str) -> None:
    problems = check_clip(clip)
    if problems:
        raise AmsError(f"{origin}: {problems[0]}")
