"""Human motion sources → keypoints (T, K, 3) in metres, Z-up, with their frame rate.

BVH goes through our reader and skeleton maps; joint-position arrays (holosoma MoCap .npy,
OMOMO/InterMimic .pt, or any .npy with a JSON sidecar) are already positions; AMASS needs
the licensed SMPL-H/SMPL-X body model, which we never ship, so its absence is one clear line.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ams.errors import AmsError, ClipError
from ams.retarget import bvh as bvh_io
from ams.retarget.skeletons import (
    HOLOSOMA_MOCAP_JOINT_NAMES,
    MAPPED,
    SMPLH_JOINT_NAMES,
    SkeletonMap,
    builtin_map,
    detect_map,
)

FORMATS = ("bvh", "amass", "joints")
SUFFIXES = {"bvh": (".bvh",), "amass": (".npz",), "joints": (".npy", ".pt")}
HOLOSOMA_MOCAP_FPS = 120.0
OMOMO_FPS = 30.0
_OMOMO_COLUMNS = slice(162, 162 + 52 * 3)  # joint positions inside an InterMimic row
BODY_MODEL_FILES = ("SMPLH_NEUTRAL.npz", "SMPLX_NEUTRAL.npz", "SMPLH_MALE.npz",
                    "SMPLH_FEMALE.npz", "SMPLX_MALE.npz", "SMPLX_FEMALE.npz")


@dataclass
class HumanMotion:
    """Named joint positions of one human clip, metres, Z-up (floor anywhere)."""

    name: str
    origin: str
    fps: float
    joint_names: list[str]
    positions: np.ndarray  # (T, J, 3)
    skeleton: SkeletonMap | None = None  # the map the reader chose (BVH), else detected
    conventions: dict | None = None  # what the reader detected or was told (BVH)

    def keypoints(self, skeleton: SkeletonMap | None = None) -> np.ndarray:
        skeleton = (skeleton or self.skeleton
                    or detect_map(self.joint_names, self.origin))
        missing = skeleton.missing(self.joint_names)
        if missing:
            raise ClipError(f"{self.origin}: skeleton map {skeleton.name} needs joints "
                            f"{', '.join(missing)}")
        return skeleton.keypoints(self.positions, self.joint_names)


def read_bvh(path: Path, unit: float | None = None, skeleton: SkeletonMap | None = None,
             up: str | None = None) -> HumanMotion:
    """A BVH clip in any joint-naming convention, unit and up axis.

    The mapping is a built-in one when the names fit it, else found from the names,
    hierarchy and rest pose (ams.retarget.automap); a partial ``skeleton`` (from
    --skeleton-map) completes or overrides it. The up axis comes from the direction of the
    legs, the unit from their length; ``unit`` and ``up`` override them. What was used is
    in ``conventions``.
    """
    from ams.retarget.automap import Skeleton, auto_map

    data = bvh_io.parse_bvh(path)
    origin = str(path)
    if up is not None and up not in bvh_io.UP_ROTATIONS:
        raise ClipError(f"--up must be one of {', '.join(bvh_io.UP_ROTATIONS)}, got {up!r}")
    up_given = up is not None
    complete = skeleton is not None and all(k in skeleton.joints for k in MAPPED)
    chosen = skeleton if complete else builtin_map(data.joint_names)
    how = "skeleton map" if complete else "built-in" if chosen else ""
    if chosen is None:  # the names-only pass needs no geometry: it finds the legs for --up
        from ams.retarget.automap import map_by_names

        named = {**map_by_names(Skeleton(data.joint_names, data.parents,
                                         bvh_io.rest_positions(data, 1.0))),
                 **(skeleton.joints if skeleton else {})}
    else:
        named = chosen.joints
    legs = [(named[f"{s}_hip"], named[f"{s}_ankle"]) for s in ("left", "right")
            if f"{s}_hip" in named and f"{s}_ankle" in named]
    up = up or bvh_io.detect_up(data, legs or None)
    rotation = bvh_io.UP_ROTATIONS[up]
    if chosen is None:
        sk = Skeleton(data.joint_names, data.parents, bvh_io.rest_positions(data, 1.0, rotation))
        chosen, how = auto_map(sk, origin, skeleton.joints if skeleton else None)
    missing = chosen.missing(data.joint_names)
    if missing:
        raise ClipError(f"{origin}: skeleton map {chosen.name} needs joints "
                        f"{', '.join(missing)} (joints: {', '.join(data.joint_names)})")
    leg = tuple(chosen.joints[k] for k in ("left_hip", "left_knee", "left_ankle"))
    scale = unit or bvh_io.detect_unit(data, leg)
    positions = bvh_io.joint_positions(data, scale, rotation)
    ankles = [data.joint_names.index(chosen.joints[f"{s}_ankle"]) for s in ("left", "right")]
    toes = [data.joint_names.index(chosen.joints[f"{s}_toe"]) for s in ("left", "right")]
    rest = bvh_io.rest_positions(data, scale, rotation)
    facing = (rest[toes] - rest[ankles]).mean(0)
    conventions = {
        "skeleton": chosen.name, "mapping": how, "joints": dict(chosen.joints),
        "unit": bvh_io.unit_name(scale) + ("" if unit else ", detected"),
        "up": up + ("" if up_given else ", detected"),
        "facing_deg": round(float(np.degrees(np.arctan2(facing[1], facing[0]))), 1),
    }
    return HumanMotion(path.stem, origin, data.fps, data.joint_names, positions,
                       chosen, conventions)


def read_joints(path: Path, fps: float | None = None) -> HumanMotion:
    """(T, J, 3) positions; names and fps from ``PATH.json`` or the known demo layouts."""
    origin = str(path)
    sidecar = path.with_suffix(path.suffix + ".json")
    names: list[str] | None = None
    file_fps: float | None = None
    if sidecar.exists():
        try:
            meta = json.loads(sidecar.read_text())
            names, file_fps = [str(n) for n in meta["joint_names"]], float(meta["fps"])
        except (ValueError, KeyError, TypeError) as exc:
            raise ClipError(f"{sidecar}: needs joint_names and fps ({exc})") from None
    try:
        if path.suffix == ".pt":
            import torch

            raw = torch.load(path, map_location="cpu", weights_only=True)
            table = raw.detach().numpy() if hasattr(raw, "detach") else np.asarray(raw)
            if table.ndim != 2 or table.shape[1] < _OMOMO_COLUMNS.stop:
                raise ClipError(f"{origin}: not an OMOMO/InterMimic table, shape "
                                f"{table.shape}")
            positions = table[:, _OMOMO_COLUMNS].reshape(-1, 52, 3)
            names, file_fps = names or list(SMPLH_JOINT_NAMES), file_fps or OMOMO_FPS
        else:
            positions = np.load(path, allow_pickle=False)
    except ClipError:
        raise
    except Exception as exc:
        raise ClipError(f"{origin}: unreadable ({type(exc).__name__}: {exc})") from None
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[0] < 2:
        raise ClipError(f"{origin}: expected (T>=2, J, 3) positions, got {positions.shape}")
    if names is None and positions.shape[1] == len(HOLOSOMA_MOCAP_JOINT_NAMES):
        names, file_fps = list(HOLOSOMA_MOCAP_JOINT_NAMES), file_fps or HOLOSOMA_MOCAP_FPS
    if names is None or len(names) != positions.shape[1]:
        raise ClipError(f"{origin}: {positions.shape[1]} joints and no matching names; "
                        f"write {sidecar.name} with joint_names and fps")
    if not np.all(np.isfinite(positions)):
        raise ClipError(f"{origin}: positions have NaN or infinite values")
    return HumanMotion(path.stem, origin, float(fps or file_fps or 0) or _no_fps(origin),
                       names, positions)


def _no_fps(origin: str) -> float:
    raise ClipError(f"{origin}: frame rate unknown; pass --source-fps")


def require_body_model(body_model: Path | None) -> Path:
    """The SMPL-H/SMPL-X model folder, or one line saying exactly what is missing."""
    where = ", ".join(BODY_MODEL_FILES)
    if body_model is None:
        raise AmsError("--format amass needs the licensed SMPL-H or SMPL-X body model: pass "
                       f"--body-model DIR with one of {where} (download from "
                       "https://mano.is.tue.mpg.de or https://smpl-x.is.tue.mpg.de)")
    found = [f for f in BODY_MODEL_FILES if (Path(body_model) / f).exists()]
    if not found:
        raise AmsError(f"--body-model {body_model}: none of {where} is there")
    return Path(body_model) / found[0]


def read_amass(path: Path, body_model: Path | None) -> HumanMotion:
    """An AMASS parameter clip through the user's SMPL-H/SMPL-X model (body joints)."""
    from ams.retarget.smpl import SMPL_BODY_JOINTS, amass_joint_positions

    model = require_body_model(body_model)
    positions, fps = amass_joint_positions(path, model)
    return HumanMotion(path.stem, str(path), fps, list(SMPL_BODY_JOINTS), positions)


def list_sources(paths: list[Path], fmt: str) -> list[Path]:
    """Files of ``fmt`` in ``paths`` (folders searched recursively), sorted, no duplicates."""
    if fmt not in FORMATS:
        raise AmsError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    found: list[Path] = []
    for path in paths:
        if path.is_dir():
            found += sorted(p for p in path.rglob("*") if p.suffix.lower() in SUFFIXES[fmt])
        elif path.exists():
            found.append(path)
        else:
            raise AmsError(f"{path}: no such file or folder")
    if not found:
        raise AmsError(f"no {fmt} files in {', '.join(map(str, paths))}")
    return list(dict.fromkeys(found))
