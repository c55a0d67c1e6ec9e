"""A small, strict BVH reader: hierarchy, channels and motion to world joint positions.

We keep our own instead of a PyPI parser because real files need precise failure modes (one
``ClipError`` line naming the file) and tolerance of a wrong ``Frames:`` count, and because
forward kinematics over all frames is a few vectorised lines with scipy.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ams.errors import ClipError

_POSITION = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
_ROTATION = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}

# Metres per file unit, tried in order; the one giving a plausible leg length wins.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.056444}
_PLAUSIBLE_LEG_M = 0.85

# Rotations taking a file's up axis to ours (MuJoCo's +Z), right-handed. BVH is usually
# Y-up: +90° about x, so (x, y, z) → (x, −z, y); some exporters write Z-up.
UP_ROTATIONS: dict[str, np.ndarray] = {
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "z": np.eye(3),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "-z": np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
    "x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
}
Y_UP_TO_Z_UP = UP_ROTATIONS["y"]


@dataclass
class Bvh:
    """One BVH file: a joint tree with rest offsets and per-frame channel values."""

    origin: str
    joint_names: list[str]
    parents: list[int]  # -1 for the root
    offsets: np.ndarray  # (J, 3) in file units
    channels: list[list[str]]
    motion: np.ndarray  # (T, C) channel values, degrees for rotations
    frame_time: float

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def frames(self) -> int:
        return int(self.motion.shape[0])


def _fail(origin: str, message: str) -> ClipError:
    return ClipError(f"{origin}: {message}")


def parse_bvh(path: str | Path) -> Bvh:
    """Read a BVH file; every malformed input raises one ``ClipError`` naming the file."""
    path = Path(path)
    origin = str(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise _fail(origin, f"cannot read ({exc.strerror or exc})") from None
    head, sep, motion_text = text.partition("MOTION")
    if "HIERARCHY" not in head:
        raise _fail(origin, "not a BVH file (no HIERARCHY section)")
    if not sep:
        raise _fail(origin, "no MOTION section")
    tokens = head.split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    pending: int | None = None
    i = tokens.index("HIERARCHY") + 1
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif tok == "End":  # End Site: an offset with no channels, not a joint
                depth, i = 0, i + 2
                while True:
                    depth += {"{": 1, "}": -1}.get(tokens[i], 0)
                    i += 1
                    if depth == 0:
                        break
            elif tok == "{":
                if pending is None:
                    raise _fail(origin, "unbalanced braces in HIERARCHY")
                stack.append(pending)
                pending = None
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                offsets[stack[-1]] = [float(v) for v in tokens[i + 1:i + 4]]
                i += 4
            elif tok == "CHANNELS":
                count = int(tokens[i + 1])
                chans = tokens[i + 2:i + 2 + count]
                unknown = [c for c in chans if c not in _POSITION and c not in _ROTATION]
                if unknown:
                    raise _fail(origin, f"unknown channel {unknown[0]!r} on joint "
                                f"{names[stack[-1]]!r}")
                channels[stack[-1]] = chans
                i += 2 + count
            else:
                raise _fail(origin, f"unexpected token {tok!r} in HIERARCHY")
    except (IndexError, ValueError):
        raise _fail(origin, "truncated or malformed HIERARCHY") from None
    if not names or stack:
        raise _fail(origin, "empty or unbalanced HIERARCHY")
    return Bvh(origin, names, parents, np.array(offsets), channels,
               *_parse_motion(origin, motion_text, sum(len(c) for c in channels)))


def _parse_motion(origin: str, text: str, width: int) -> tuple[np.ndarray, float]:
    lines = [line for line in text.splitlines() if line.strip()]
    declared: int | None = None
    frame_time: float | None = None
    body: list[str] = []
    for line in lines:
        key = line.strip().lower()
        if key.startswith("frames:"):
            try:
                declared = int(key.split(":", 1)[1])
            except ValueError:
                raise _fail(origin, f"bad frame count {line.strip()!r}") from None
        elif key.startswith("frame time:"):
            try:
                frame_time = float(key.split(":", 1)[1])
            except ValueError:
                raise _fail(origin, f"bad frame time {line.strip()!r}") from None
        else:
            body.append(line)
    if frame_time is None or not np.isfinite(frame_time) or frame_time <= 0:
        raise _fail(origin, "MOTION has no positive 'Frame Time:'")
    if not body:
        raise _fail(origin, "MOTION has zero frames")
    try:
        rows = [np.array(line.split(), dtype=np.float64) for line in body]
    except ValueError:
        raise _fail(origin, "MOTION has a non-numeric value") from None
    bad = [k for k, row in enumerate(rows) if row.shape[0] != width]
    if bad:
        raise _fail(origin, f"frame {bad[0]} has {rows[bad[0]].shape[0]} values, the "
                    f"HIERARCHY declares {width} channels")
    motion = np.stack(rows)
    if not np.all(np.isfinite(motion)):
        frame = int(np.flatnonzero(~np.isfinite(motion).all(axis=1))[0])
        raise _fail(origin, f"MOTION has NaN or infinite values (first at frame {frame})")
    if declared is not None and declared != motion.shape[0]:
        warnings.warn(f"{origin}: header declares {declared} frames, file has "
                      f"{motion.shape[0]}; using {motion.shape[0]}", stacklevel=2)
    return motion, frame_time


def detect_unit(bvh: Bvh, leg: tuple[str, ...]) -> float:
    """Metres per file unit, from the rest length of ``leg`` (hip, knee, ankle joint names):
    the unit that makes it closest to a human leg's 0.85 m."""
    rest = rest_positions(bvh, 1.0, np.eye(3))
    index = [bvh.joint_names.index(n) for n in leg]
    length = sum(np.linalg.norm(rest[b] - rest[a]) for a, b in zip(index, index[1:], strict=False))
    return min(UNITS.values(), key=lambda s: abs(np.log(length * s / _PLAUSIBLE_LEG_M)))


def unit_name(scale: float) -> str:
    """``cm (0.01 m)`` for a known unit, else the number."""
    names = [k for k, v in UNITS.items() if abs(v - scale) < 1e-12]
    return f"{names[0]} ({scale:g} m)" if names else f"{scale:g} m"


def parse_unit(text: str) -> float:
    """--unit: a unit name (m, cm, mm, inch, cmu) or metres per file unit."""
    if text in UNITS:
        return UNITS[text]
    try:
        value = float(text)
    except ValueError:
        raise ClipError(f"--unit must be one of {', '.join(UNITS)} or metres per file "
                        f"unit, got {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise ClipError(f"--unit must be positive, got {text!r}")
    return value


def detect_up(bvh: Bvh, legs: list[tuple[str, str]] | None = None) -> str:
    """The file's up axis from its rest pose: opposite to the legs (hip → ankle) when
    they are known, else the longest axis along which the two lowest leaves (the feet) sit
    at one height."""
    rest = rest_positions(bvh, 1.0, np.eye(3))
    if legs:
        down = np.mean([rest[bvh.joint_names.index(a)] - rest[bvh.joint_names.index(h)]
                        for h, a in legs], axis=0)
        axis = int(np.argmax(np.abs(down)))
        return ("-" if down[axis] > 0 else "") + "xyz"[axis]
    leaves = [j for j in range(len(bvh.joint_names)) if j not in set(bvh.parents)]
    best, best_extent = "y", -1.0
    for name, rotation in UP_ROTATIONS.items():
        z = (rest @ rotation.T)[leaves, 2]
        extent = float(z.max() - z.min())
        low = np.sort(z)[:2]
        if len(low) == 2 and low[1] - low[0] < 0.05 * extent and extent > best_extent \
                and z.max() - low[0] > 0.5 * extent:
            best, best_extent = name, extent
    return best


def joint_positions(bvh: Bvh, unit: float, up: np.ndarray = Y_UP_TO_Z_UP) -> np.ndarray:
    """World positions (T, J, 3) in metres, Z-up (``up``: the file's axes → ours), from the
    channels by forward kinematics."""
    frames, count = bvh.frames, len(bvh.joint_names)
    rot = np.empty((frames, count, 3, 3))
    pos = np.empty((frames, count, 3))
    column = 0
    for j in range(count):
        chans = bvh.channels[j]
        local_t = np.tile(bvh.offsets[j], (frames, 1))
        order = "".join(_ROTATION[c] for c in chans if c in _ROTATION)
        angles = np.stack([bvh.motion[:, column + k] for k, c in enumerate(chans)
                           if c in _ROTATION], axis=1) if order else None
        for k, c in enumerate(chans):
            if c in _POSITION:
                local_t[:, _POSITION[c]] = bvh.motion[:, column + k]
        column += len(chans)
        # Intrinsic rotations in channel order (uppercase = intrinsic in scipy).
        local_r = (Rotation.from_euler(order, angles, degrees=True).as_matrix() if order
                   else np.tile(np.eye(3), (frames, 1, 1)))
        parent = bvh.parents[j]
        if parent < 0:
            rot[:, j], pos[:, j] = local_r, local_t
        else:
            rot[:, j] = rot[:, parent] @ local_r
            pos[:, j] = pos[:, parent] + np.einsum("tij,tj->ti", rot[:, parent], local_t)
    return (pos * unit) @ up.T


def rest_positions(bvh: Bvh, unit: float, up: np.ndarray = Y_UP_TO_Z_UP) -> np.ndarray:
    """Joint positions (J, 3) in metres of the rest pose (all rotations zero, root at 0)."""
    pos = np.zeros((len(bvh.joint_names), 3))
    for j, parent in enumerate(bvh.parents):
        if parent >= 0:
            pos[j] = pos[parent] + bvh.offsets[j]
    return (pos * unit) @ up.T
