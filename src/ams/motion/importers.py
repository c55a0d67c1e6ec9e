"""Read motions from other projects' files into one raw form, then onto a G1 variant.

Supported: AMS clips, BeyondMimic/mjlab npz, holosoma npz (root pose inside ``joint_pos``),
the AMS public generator's pkl and GMR's pkl. Only the root trajectory and joint positions
are taken from a file; ``clip_from_joints`` derives everything else.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ams.errors import ClipError
from ams.motion import quat
from ams.motion.clip import Clip, clip_from_joints, npz_text
from ams.motion.safe_pickle import load_pickle
from ams.robot import LOCKED_IN_23DOF, Robot, load_robot

# A dropped (locked) joint further than this from zero changes the motion visibly.
DROPPED_JOINT_WARN_RAD = 0.2
DEFAULT_FPS = 50.0


@dataclass
class RawMotion:
    """A motion as read from a file: root trajectory and named joint positions."""

    name: str
    fps: float
    joint_names: list[str]
    joint_pos: np.ndarray  # (T, J)
    root_pos: np.ndarray  # (T, 3)
    root_quat: np.ndarray  # (T, 4) wxyz
    origin: str  # the file it came from, for messages
    source: str | None = None
    support_foot: str | None = None
    contacts: np.ndarray | None = None


def _default_joint_names(count: int, origin: str) -> list[str]:
    for variant in ("g1_29dof", "g1_23dof"):
        robot = load_robot(variant)
        if robot.num_dof == count:
            return list(robot.joint_names)
    raise ClipError(f"{origin}: {count} joints without joint_names; expected 23 or 29 (G1)")


def _array(data: dict, key: str, origin: str, ndim: int) -> np.ndarray:
    if key not in data:
        raise ClipError(f"{origin}: missing {key!r}")
    try:
        value = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise ClipError(f"{origin}: {key!r} is not numeric") from None
    if value.ndim != ndim:
        raise ClipError(f"{origin}: {key!r} must have {ndim} dimensions, got shape {value.shape}")
    return value


def _scalar(value: object, what: str = "fps") -> float:
    """One finite positive number from a file's field, or a ClipError saying what it was."""
    try:
        items = np.asarray(value).reshape(-1)
        number = float(items[0]) if items.size == 1 else float("nan")
    except (TypeError, ValueError):
        number = float("nan")
    if not (np.isfinite(number) and number > 0):
        raise ClipError(f"{what} must be one positive number, got {value!r}")
    return number


def _field_fps(data, default: float, origin: object) -> float:
    if "fps" not in data:
        return default
    try:
        return _scalar(data["fps"])
    except ClipError as exc:
        raise ClipError(f"{origin}: {exc}") from None


def _support_foot(value: object) -> str | None:
    if value is None:
        return None
    item = np.asarray(value).reshape(-1)
    if item.size == 0:
        return None
    first = item[0]
    if isinstance(first, str | np.str_):
        text = str(first).lower()
        return text if text in ("left", "right") else None
    return ("left", "right")[int(first)] if int(first) in (0, 1) else None


def _from_npz(path: Path) -> list[RawMotion]:
    origin = str(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except FileNotFoundError:
        raise ClipError(f"{path}: no such file") from None
    except Exception as exc:
        raise ClipError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None
    joint_pos = _array(data, "joint_pos", origin, 2)
    fps = _field_fps(data, DEFAULT_FPS, path)
    names = [str(n) for n in data["joint_names"]] if "joint_names" in data else None
    extra = joint_pos.shape[1] - (len(names) if names else 0)
    if names is not None and extra == 7:  # holosoma: [root xyz, root wxyz, joints]
        return [RawMotion(path.stem, fps, names, joint_pos[:, 7:], joint_pos[:, :3],
                          joint_pos[:, 3:7], origin)]
    names = names or _default_joint_names(joint_pos.shape[1], origin)
    if len(names) != joint_pos.shape[1]:
        raise ClipError(f"{origin}: joint_pos has {joint_pos.shape[1]} columns "
                        f"but {len(names)} joint_names")
    body_pos = _array(data, "body_pos_w", origin, 3)
    body_quat = _array(data, "body_quat_w", origin, 3)
    root = 0
    if "body_names" in data:
        body_names = [str(n) for n in data["body_names"]]
        root = body_names.index("pelvis") if "pelvis" in body_names else 0
    is_ams = "contacts" in data and "source" in data
    return [RawMotion(
        path.stem, fps, names, joint_pos, body_pos[:, root], body_quat[:, root], origin,
        source=npz_text(data["source"]) if is_ams else None,
        support_foot=_support_foot(data.get("support_foot")) if is_ams else None,
        contacts=np.asarray(data["contacts"], dtype=bool) if is_ams else None,
    )]


def _from_pickle_dict(name: str, data: dict, origin: str) -> RawMotion:
    if {"root_trans_offset", "root_rot", "dof"} <= data.keys():  # AMS public generator
        root_pos = _array(data, "root_trans_offset", origin, 2)
        root_rot = _array(data, "root_rot", origin, 2)
        dof = np.asarray(data["dof"], dtype=np.float64)
        dof = dof.reshape(dof.shape[0], -1) if dof.ndim == 3 else dof
        support = _support_foot(data.get("stance_leg"))
        source = "synthetic"
    elif {"root_pos", "root_rot", "dof_pos"} <= data.keys():  # GMR
        root_pos = _array(data, "root_pos", origin, 2)
        root_rot = _array(data, "root_rot", origin, 2)
        dof = _array(data, "dof_pos", origin, 2)
        support, source = None, None
    else:
        keys = ", ".join(sorted(map(str, data.keys()))[:8]) or "none"
        raise ClipError(f"{origin}: not a motion pickle (keys: {keys}); expected AMS "
                        "(root_trans_offset, root_rot, dof) or GMR (root_pos, root_rot, dof_pos)")
    if root_rot.shape[-1] != 4:
        raise ClipError(f"{origin}: root_rot must be (T, 4) xyzw, got {root_rot.shape}")
    fps = _field_fps(data, 30.0, origin)
    names = _default_joint_names(dof.shape[1], origin)
    return RawMotion(name, fps, names, dof, root_pos, quat.xyzw_to_wxyz(root_rot), origin,
                     source=source, support_foot=support)


def _from_pickle(path: Path) -> list[RawMotion]:
    data = load_pickle(path)
    if not isinstance(data, dict):
        raise ClipError(f"{path}: not a motion pickle (a {type(data).__name__}, expected a dict)")
    if data and all(isinstance(v, dict) for v in data.values()):  # {clip name: motion}
        return [_from_pickle_dict(f"{path.stem}_{key}" if len(data) > 1 else path.stem,
                                  value, f"{path}[{key}]") for key, value in data.items()]
    return [_from_pickle_dict(path.stem, data, str(path))]


def read_motions(path: str | Path) -> list[RawMotion]:
    """All motions in one file (a pickle may hold several)."""
    path = Path(path)
    if not path.exists():
        raise ClipError(f"{path}: no such file")
    if path.suffix == ".npz":
        return _from_npz(path)
    if path.suffix in (".pkl", ".pickle"):
        return _from_pickle(path)
    raise ClipError(f"{path}: unknown motion format {path.suffix!r} (expected .npz or .pkl)")


def map_joints(raw: RawMotion, robot: Robot,
               warn_rad: float = DROPPED_JOINT_WARN_RAD) -> np.ndarray:
    """Joint positions in the robot's order; locked joints dropped, absent ones at zero."""
    unknown = [n for n in raw.joint_names if n not in robot.joint_names
               and n not in LOCKED_IN_23DOF]
    if unknown:
        raise ClipError(f"{raw.origin}: joints unknown to {robot.name}: {', '.join(unknown)}")
    index = {n: i for i, n in enumerate(raw.joint_names)}
    out = np.zeros((raw.joint_pos.shape[0], robot.num_dof))
    for j, name in enumerate(robot.joint_names):
        if name in index:
            out[:, j] = raw.joint_pos[:, index[name]]
    for name in raw.joint_names:
        if name not in robot.joint_names:
            peak = float(np.max(np.abs(raw.joint_pos[:, index[name]])))
            if peak > warn_rad:
                warnings.warn(f"{raw.origin}: dropped joint {name} reaches {peak:.2f} rad "
                              f"on {robot.name}", stacklevel=2)
    return out


def resample(times: np.ndarray, fps: float, root_pos: np.ndarray, root_quat: np.ndarray,
             joint_pos: np.ndarray, contacts: np.ndarray | None):
    """Values at ``fps`` over the same duration: linear for positions, slerp for rotation,
    nearest frame for contact labels."""
    new_times = np.arange(0.0, times[-1] + 1e-9, 1.0 / fps)

    def lerp(values: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(new_times, times, values[:, k])
                         for k in range(values.shape[1])], axis=1)

    nearest = None
    if contacts is not None:
        index = np.rint(np.interp(new_times, times, np.arange(len(times)))).astype(int)
        nearest = contacts[index]
    return lerp(root_pos), quat.slerp(times, root_quat, new_times), lerp(joint_pos), nearest


def to_clip(raw: RawMotion, robot: Robot, fps: float = DEFAULT_FPS,
            source: str | None = None) -> Clip:
    """Map a raw motion onto ``robot`` at ``fps`` and derive the full clip."""
    frames = raw.joint_pos.shape[0]
    if frames < 2:
        raise ClipError(f"{raw.origin}: needs at least 2 frames, has {frames}")
    if raw.fps <= 0 or not np.isfinite(raw.fps):
        raise ClipError(f"{raw.origin}: fps must be positive, got {raw.fps}")
    for label, array, width in (("root position", raw.root_pos, 3),
                                ("root quaternion", raw.root_quat, 4)):
        if array.shape != (frames, width):
            raise ClipError(f"{raw.origin}: {label} must be ({frames}, {width}), got {array.shape}")
    for label, array in (("joint positions", raw.joint_pos), ("root position", raw.root_pos),
                         ("root quaternion", raw.root_quat)):
        if not np.all(np.isfinite(array)):
            raise ClipError(f"{raw.origin}: {label} contain NaN or infinite values")
    if np.any(np.linalg.norm(raw.root_quat, axis=1) < 1e-6):
        raise ClipError(f"{raw.origin}: root quaternion has zero-length rows")
    joints = map_joints(raw, robot)
    root_quat = quat.continuous(quat.normalize(raw.root_quat))
    root_pos, contacts = raw.root_pos, raw.contacts
    if contacts is not None and contacts.shape != (frames, 2):
        contacts = None
    if abs(raw.fps - fps) > 1e-6:
        times = np.arange(frames) / raw.fps
        root_pos, root_quat, joints, contacts = resample(times, fps, root_pos, root_quat,
                                                         joints, contacts)
    return clip_from_joints(
        robot, name=raw.name, fps=fps, root_pos=root_pos, root_quat=root_quat,
        joint_pos=joints, source=source or raw.source or "mocap",
        support_foot=raw.support_foot, contacts=contacts,
    )


def import_file(path: str | Path, robot: Robot, fps: float = DEFAULT_FPS,
                source: str | None = None) -> list[Clip]:
    """Every motion in ``path`` as clips on ``robot``."""
    return [to_clip(raw, robot, fps, source) for raw in read_motions(path)]


def motion_files(sources: list[Path]) -> list[Path]:
    """The motion files named or found (recursively, .npz and .pkl) in folders."""
    files: list[Path] = []
    for item in sources:
        files += sorted(item.rglob("*.np[z]")) + sorted(item.rglob("*.pkl")) \
            if item.is_dir() else [item]
    if not files:
        raise ClipError("no motion files found in " + ", ".join(map(str, sources)))
    return files


def import_motions(sources: list[Path], robot: Robot, fps: float = DEFAULT_FPS,
                   source: str | None = None) -> list[Clip]:
    """Every clip of every file, each passing ``ams motion check``'s rules: an import
    refuses what the check would refuse, before anything is written."""
    from ams.motion.validate import check_clip

    clips = []
    for path in motion_files(sources):
        for clip in import_file(path, robot, fps, source):
            problems = check_clip(clip)
            if problems:
                raise ClipError(f"{path}: {clip.name}: {problems[0]}")
            clips.append(clip)
    return clips
