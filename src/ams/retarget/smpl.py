"""AMASS clips (SMPL-H / SMPL-X parameters) → body joint positions with the user's model.

Only joint positions are needed for retargeting, so we evaluate the model's skeleton, not
its mesh: rest joints J = J_regressor · (v_template + shapedirs · β), then forward
kinematics of the axis-angle poses along the kinematic tree, plus the root translation.
The body model is licensed and never shipped; it is read from the user's ``.npz`` file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ams.errors import ClipError

# The 22 body joints shared by SMPL, SMPL-H and SMPL-X, in their native order.
SMPL_BODY_JOINTS = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
]
BODY_MODEL_KEYS = ("v_template", "shapedirs", "J_regressor", "kintree_table")


def _npz(path: Path, what: str) -> dict[str, np.ndarray]:
    if path.suffix != ".npz":
        raise ClipError(f"{path}: {what} must be an .npz (pickled models may run code; "
                        "convert them to .npz once)")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except Exception as exc:
        raise ClipError(f"{path}: unreadable {what} ({type(exc).__name__}: {exc})") from None


def rest_joints(model: dict[str, np.ndarray], betas: np.ndarray, origin: str
                ) -> tuple[np.ndarray, np.ndarray]:
    """(J, 3) rest joint positions for shape ``betas`` and the (J,) parent indices."""
    missing = [k for k in BODY_MODEL_KEYS if k not in model]
    if missing:
        raise ClipError(f"{origin}: not a SMPL body model, missing {', '.join(missing)}")
    shapedirs = model["shapedirs"]
    count = min(len(betas), shapedirs.shape[-1])
    vertices = model["v_template"] + shapedirs[..., :count] @ betas[:count]
    joints = model["J_regressor"] @ vertices
    parents = model["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    return joints, parents


def forward_kinematics(rest: np.ndarray, parents: np.ndarray, poses: np.ndarray,
                       trans: np.ndarray) -> np.ndarray:
    """(T, J, 3) world joint positions from axis-angle poses (T, J, 3) and root trans."""
    frames, count = poses.shape[:2]
    local = Rotation.from_rotvec(poses.reshape(-1, 3)).as_matrix().reshape(frames, count, 3, 3)
    world_rot = np.empty_like(local)
    world_pos = np.empty((frames, count, 3))
    for j in range(count):
        p = parents[j]
        if p < 0:
            world_rot[:, j] = local[:, j]
            world_pos[:, j] = rest[j] + trans
        else:
            world_rot[:, j] = world_rot[:, p] @ local[:, j]
            world_pos[:, j] = world_pos[:, p] + world_rot[:, p] @ (rest[j] - rest[p])
    return world_pos


def amass_joint_positions(path: Path, model_path: Path) -> tuple[np.ndarray, float]:
    """(T, 22, 3) body joints (native SMPL order) and the frame rate of an AMASS clip."""
    motion = _npz(path, "AMASS clip")
    for key in ("poses", "trans"):
        if key not in motion:
            raise ClipError(f"{path}: not an AMASS clip, missing {key!r}")
    fps_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in motion), None)
    if fps_key is None:
        raise ClipError(f"{path}: no mocap_framerate")
    poses = np.asarray(motion["poses"], dtype=np.float64)
    trans = np.asarray(motion["trans"], dtype=np.float64)
    body = len(SMPL_BODY_JOINTS)
    if poses.ndim != 2 or poses.shape[1] < 3 * body or trans.shape != (len(poses), 3):
        raise ClipError(f"{path}: poses {poses.shape} / trans {trans.shape} do not match")
    if len(poses) < 2 or not (np.isfinite(poses).all() and np.isfinite(trans).all()):
        raise ClipError(f"{path}: needs at least 2 finite frames")
    model = _npz(model_path, "body model")
    betas = np.asarray(motion.get("betas", np.zeros(10)), dtype=np.float64).reshape(-1)
    rest, parents = rest_joints(model, betas, str(model_path))
    if rest.shape[0] < body:
        raise ClipError(f"{model_path}: has {rest.shape[0]} joints, SMPL needs {body}")
    positions = forward_kinematics(rest[:body], parents[:body],
                                   poses[:, :3 * body].reshape(-1, body, 3), trans)
    return positions, float(np.asarray(motion[fps_key]).reshape(-1)[0])
