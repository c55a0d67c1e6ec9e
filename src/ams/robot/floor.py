"""How far down each collision geom of the robot reaches: the floor rule's one home.

A clip is on the floor when every foot it labels in contact touches z = 0 and no geom
sinks below it, both within ``FLOOR_TOLERANCE_M``. The clip checks, the retargeting filter
and import all judge clips by this rule (our retargeting stays within 6–7 mm of it).
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ams.motion.quat import wxyz_to_xyzw
from ams.robot.model import Robot

FLOOR_TOLERANCE_M = 0.01
_SPHERE, _CAPSULE = int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)


def collision_geoms(model: mujoco.MjModel) -> list[int]:
    """The geoms the floor rule judges: the capsule and sphere collision geoms."""
    return [g for g in range(model.ngeom) if model.geom(g).name.endswith("_collision")
            and model.geom_type[g] in (_SPHERE, _CAPSULE)]


def lowest_z(model: mujoco.MjModel, geoms, centre_z: np.ndarray,
             axis_z: np.ndarray) -> np.ndarray:
    """Lowest z of each capsule or sphere in ``geoms`` (last axis) from its centre's height
    and the vertical component of its axis (MuJoCo's ``geom_xpos[:, 2]``,
    ``geom_xmat[:, 8]``)."""
    half = np.where(model.geom_type[geoms] == _CAPSULE, model.geom_size[geoms, 1], 0.0)
    return centre_z - np.abs(axis_z) * half - model.geom_size[geoms, 0]


def geom_low_points(robot: Robot, body_pos_w: np.ndarray, body_quat_w: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(T, G) lowest z of every capsule/sphere collision geom and (G,) the index of the
    foot (0 left, 1 right, -1 none) it belongs to, from body poses (T, B, 3) and (T, B, 4)."""
    model = robot.model
    geoms = collision_geoms(model)
    bodies = [robot.body_names.index(model.body(model.geom_bodyid[g]).name) for g in geoms]
    frames = body_pos_w.shape[0]
    rot = Rotation.from_quat(wxyz_to_xyzw(body_quat_w[:, bodies].reshape(-1, 4)))
    local = np.tile(model.geom_pos[geoms], (frames, 1))
    centre = rot.apply(local).reshape(frames, len(geoms), 3) + body_pos_w[:, bodies]
    geom_rot = Rotation.from_quat(wxyz_to_xyzw(np.tile(model.geom_quat[geoms], (frames, 1))))
    axis_z = (rot * geom_rot).apply([0.0, 0.0, 1.0])[:, 2].reshape(frames, len(geoms))
    low = lowest_z(model, geoms, centre[..., 2], axis_z)
    feet = [robot.body_names.index(b) for b in robot.foot_bodies]
    foot = np.array([feet.index(b) if b in feet else -1 for b in bodies])
    return low, foot


def foot_clearance(robot: Robot, body_pos_w: np.ndarray, body_quat_w: np.ndarray
                   ) -> np.ndarray:
    """(T, 2) height above the floor of each foot's lowest collision point [left, right]:
    how far a foot the clip lifts is clear of the floor (a toe still down reads ~0)."""
    return _per_foot(*geom_low_points(robot, body_pos_w, body_quat_w))


def _per_foot(low: np.ndarray, foot: np.ndarray) -> np.ndarray:
    return np.stack([low[:, foot == k].min(axis=1) for k in (0, 1)], axis=1)


def floor_problems(robot: Robot, body_pos_w: np.ndarray, body_quat_w: np.ndarray,
                   contacts: np.ndarray, tolerance: float = FLOOR_TOLERANCE_M) -> list[str]:
    """Feet labelled in contact off the floor, and geoms below it, beyond ``tolerance``."""
    low, foot = geom_low_points(robot, body_pos_w, body_quat_w)
    clearance = _per_foot(low, foot)
    problems = []
    for k, name in enumerate(("left", "right")):
        sole = clearance[:, k]
        labelled = contacts[:, k]
        off = labelled & (np.abs(sole) > tolerance)
        if off.any():
            t = int(np.flatnonzero(off)[np.argmax(np.abs(sole[off]))])
            problems.append(f"the {name} foot is labelled in contact {sole[t] * 1000:+.0f} mm "
                            f"from the floor on {int(off.sum())} frames (worst frame {t}; "
                            f"tolerance {tolerance * 1000:.0f} mm)")
    sunk = low.min(axis=1) < -tolerance
    if sunk.any():
        t = int(np.argmin(low.min(axis=1)))
        problems.append(f"the robot is {-low[t].min() * 1000:.0f} mm below the floor on "
                        f"{int(sunk.sum())} frames (worst frame {t})")
    return problems

