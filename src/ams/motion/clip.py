"""The motion clip: BeyondMimic/mjlab-compatible npz plus AMS fields.

A clip is defined by its root trajectory and joint positions on a named robot; body poses
and all velocities are derived here by MuJoCo FK and finite differences, never taken from
an input file, so every clip in a library is consistent with the simulator's model.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ams.atomic import atomic_write
from ams.errors import ClipError
from ams.motion import quat
from ams.motion.contacts import foot_contacts
from ams.robot import Robot
from ams.robot.kinematics import forward_kinematics

SOURCES = ("mocap", "synthetic")
SUPPORT_FEET = ("left", "right")

ARRAY_FIELDS = {
    # name: (dtype kind, trailing shape from (J, B))
    "joint_pos": "f", "joint_vel": "f", "body_pos_w": "f", "body_quat_w": "f",
    "body_lin_vel_w": "f", "body_ang_vel_w": "f", "contacts": "b",
}


@dataclass
class Clip:
    """One motion on one robot, at a fixed frame rate."""

    name: str
    robot: str
    fps: float
    joint_names: list[str]
    joint_pos: np.ndarray  # (T, J) rad
    joint_vel: np.ndarray  # (T, J) rad/s
    body_names: list[str]  # pelvis first
    body_pos_w: np.ndarray  # (T, B, 3) m
    body_quat_w: np.ndarray  # (T, B, 4) wxyz
    body_lin_vel_w: np.ndarray  # (T, B, 3)
    body_ang_vel_w: np.ndarray  # (T, B, 3)
    contacts: np.ndarray  # (T, 2) bool [left, right]
    source: str = "mocap"
    support_foot: str | None = None

    @property
    def frames(self) -> int:
        return int(self.joint_pos.shape[0])

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps

    @property
    def root_pos(self) -> np.ndarray:
        return self.body_pos_w[:, 0]

    @property
    def root_quat(self) -> np.ndarray:
        return self.body_quat_w[:, 0]

    def to_npz_bytes(self) -> bytes:
        """Serialise deterministically (same clip → same bytes → same sha256)."""
        arrays = {
            "fps": np.array([self.fps], dtype=np.float64),
            "robot": np.array(self.robot),
            "joint_names": np.array(self.joint_names),
            "body_names": np.array(self.body_names),
            "source": np.array(self.source),
            "support_foot": np.array(self.support_foot or ""),
            "joint_pos": self.joint_pos.astype(np.float32),
            "joint_vel": self.joint_vel.astype(np.float32),
            "body_pos_w": self.body_pos_w.astype(np.float32),
            "body_quat_w": self.body_quat_w.astype(np.float32),
            "body_lin_vel_w": self.body_lin_vel_w.astype(np.float32),
            "body_ang_vel_w": self.body_ang_vel_w.astype(np.float32),
            "contacts": self.contacts.astype(bool),
        }
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for key, value in arrays.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                payload = io.BytesIO()
                np.lib.format.write_array(payload, np.ascontiguousarray(value),
                                          allow_pickle=False)
                archive.writestr(info, payload.getvalue())
        return buffer.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write atomically: a crash never leaves a half-written clip."""
        path = Path(path)
        with atomic_write(path) as handle:
            handle.write(self.to_npz_bytes())
        return path


def clip_from_joints(
    robot: Robot,
    *,
    name: str,
    fps: float,
    root_pos: np.ndarray,
    root_quat: np.ndarray,
    joint_pos: np.ndarray,
    source: str = "mocap",
    support_foot: str | None = None,
    contacts: np.ndarray | None = None,
) -> Clip:
    """Build a clip from (root pose, joints in the robot's order) by FK and differences."""
    if fps <= 0 or not np.isfinite(fps):
        raise ClipError(f"{name}: fps must be positive, got {fps}")
    if source not in SOURCES:
        raise ClipError(f"{name}: source must be one of {SOURCES}, got {source!r}")
    if support_foot not in (None, *SUPPORT_FEET):
        raise ClipError(f"{name}: support_foot must be left, right or absent")
    root_pos = np.asarray(root_pos, dtype=np.float64)
    root_quat = quat.continuous(quat.normalize(np.asarray(root_quat, dtype=np.float64)))
    joint_pos = np.asarray(joint_pos, dtype=np.float64)
    frames = joint_pos.shape[0]
    if joint_pos.shape != (frames, robot.num_dof) or frames < 2:
        raise ClipError(f"{name}: joint_pos must be (T>=2, {robot.num_dof}), got {joint_pos.shape}")
    if root_pos.shape != (frames, 3) or root_quat.shape != (frames, 4):
        raise ClipError(f"{name}: root pose must be (T,3) and (T,4) with T={frames}")
    for label, array in (("root_pos", root_pos), ("root_quat", root_quat),
                         ("joint_pos", joint_pos)):
        if not np.all(np.isfinite(array)):
            raise ClipError(f"{name}: {label} has NaN or infinite values")
    dt = 1.0 / fps
    kin = forward_kinematics(robot, root_pos, root_quat, joint_pos)
    body_quat = quat.continuous(kin.body_quat)
    if contacts is None:
        contacts = foot_contacts(kin.foot_pos, fps)
    contacts = np.asarray(contacts, dtype=bool)
    if contacts.shape != (frames, 2):
        raise ClipError(f"{name}: contacts must be (T, 2), got {contacts.shape}")
    return Clip(
        name=name,
        robot=robot.name,
        fps=float(fps),
        joint_names=list(robot.joint_names),
        joint_pos=joint_pos,
        joint_vel=np.gradient(joint_pos, dt, axis=0),
        body_names=list(robot.body_names),
        body_pos_w=kin.body_pos,
        body_quat_w=body_quat,
        body_lin_vel_w=np.gradient(kin.body_pos, dt, axis=0),
        body_ang_vel_w=quat.angular_velocity(body_quat, dt),
        contacts=contacts,
        source=source,
        support_foot=support_foot,
    )


def npz_text(value: np.ndarray) -> str:
    """A string stored in an npz as a 0-d or 1-element array."""
    return str(value.item() if value.shape == () else value.reshape(-1)[0])


def load_clip(path: str | Path) -> Clip:
    """Read an AMS clip; any unreadable or malformed file raises a one-line ClipError."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            raw = {key: data[key] for key in data.files}
    except FileNotFoundError:
        raise ClipError(f"{path}: no such file") from None
    except Exception as exc:  # zipfile, numpy and OS errors alike
        raise ClipError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None
    required = ["fps", "robot", "joint_names", "body_names", "source", *ARRAY_FIELDS]
    missing = [key for key in required if key not in raw]
    if missing:
        raise ClipError(f"{path}: not an AMS clip, missing {', '.join(missing)}")
    support = npz_text(raw["support_foot"]) if "support_foot" in raw else ""
    return Clip(
        name=path.stem,
        robot=npz_text(raw["robot"]),
        fps=float(np.asarray(raw["fps"]).reshape(-1)[0]),
        joint_names=[str(n) for n in raw["joint_names"]],
        joint_pos=raw["joint_pos"],
        joint_vel=raw["joint_vel"],
        body_names=[str(n) for n in raw["body_names"]],
        body_pos_w=raw["body_pos_w"],
        body_quat_w=raw["body_quat_w"],
        body_lin_vel_w=raw["body_lin_vel_w"],
        body_ang_vel_w=raw["body_ang_vel_w"],
        contacts=raw["contacts"],
        source=npz_text(raw["source"]),
        support_foot=support or None,
    )


def standing_clip(robot, seconds: float = 10.0, fps: float = 50.0) -> Clip:
    """The default standing pose held for ``seconds`` (needs no library, no torch)."""
    frames = max(2, int(round(seconds * fps)))
    return clip_from_joints(
        robot, name="standing", fps=fps,
        root_pos=np.tile(robot.default_root_pos, (frames, 1)),
        root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
        joint_pos=np.tile(robot.default_joint_pos, (frames, 1)),
    )
