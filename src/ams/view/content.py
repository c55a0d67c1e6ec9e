"""What `ams view` shows, read from a path: a clip, a library, an evaluation folder with
saved rollouts, or a run folder. Each clip becomes a `Track` (reference poses, and the
policy's poses where a rollout exists) in plain numpy, so the viewer and `ams render` draw
the same frames."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ams.errors import AmsError
from ams.motion.clip import Clip, load_clip
from ams.motion.library import MANIFEST, Library
from ams.robot import load_robot
from ams.robot.kinematics import forward_kinematics, qpos_batch
from ams.robot.support import sole_corners_world
from ams.task.rotations import quat_to_matrix


@dataclass
class Track:
    """One clip as the viewer plays it: frame t of every array is the clip's frame t."""

    name: str
    source: str
    split: str
    fps: float
    robot: str
    ref_qpos: np.ndarray  # (T, nq) the reference
    ref_contacts: np.ndarray  # (T, 2) bool [left, right] labels
    com_ground: np.ndarray  # (T, 2) the reference's CoM on the floor
    support_corners: np.ndarray  # (T, 2, 4, 2) sole corners of the reference's feet
    qpos: np.ndarray | None = None  # (T, nq) the policy's rollout
    contacts: np.ndarray | None = None  # (T, 2) measured foot contacts of the rollout
    error_mm: np.ndarray | None = None  # (T,) mean body-position error to the reference

    @property
    def frames(self) -> int:
        return int(self.ref_qpos.shape[0])

    @property
    def seconds(self) -> float:
        return (self.frames - 1) / self.fps

    @property
    def label(self) -> str:
        kind = "rollout" if self.qpos is not None else "reference"
        return f"{self.name} · {self.source}/{self.split} · {self.seconds:.1f} s · {kind}"


@dataclass
class Content:
    """Everything one path shows: its clips and, for a run folder, the run itself."""

    kind: str  # clip, library, evaluation or run
    path: Path
    tracks: list[Track]
    run: Path | None = None
    notes: list[str] = field(default_factory=list)


def reference_track(clip: Clip, split: str = "train") -> Track:
    """The reference of a clip, with its CoM ground point and the soles' corners."""
    robot = load_robot(clip.robot)
    root_pos, root_quat = clip.body_pos_w[:, 0], clip.body_quat_w[:, 0]
    kin = forward_kinematics(robot, root_pos, root_quat, clip.joint_pos)
    feet = [robot.body_index(b) for b in robot.foot_bodies]
    mats = quat_to_matrix(torch.as_tensor(kin.body_quat[:, feet])).numpy()
    return Track(
        name=clip.name, source=clip.source, split=split, fps=clip.fps, robot=clip.robot,
        ref_qpos=qpos_batch(robot, root_pos, root_quat, clip.joint_pos),
        ref_contacts=np.asarray(clip.contacts, dtype=bool), com_ground=kin.com[:, :2],
        support_corners=sole_corners_world(robot, kin.body_pos[:, feet], mats))


def with_rollout(track: Track, rollout: Path) -> Track:
    """Add a saved evaluation rollout (`ams eval --save-rollouts`) to its clip's track.
    Rollout step k is the clip's frame k + 1; frame 0 is the reset onto the reference."""
    with np.load(rollout, allow_pickle=False) as data:
        if "qpos" not in data.files:
            raise AmsError(f"{rollout}: has no qpos (saved by an older `ams eval`); "
                           "re-run `ams eval --save-rollouts`")
        qpos, contacts = data["qpos"], data["contacts"]
        error = np.linalg.norm(data["body_pos"] - data["ref_body_pos"], axis=-1).mean(-1)
    steps = min(len(qpos), track.frames - 1)
    track.qpos = np.concatenate([track.ref_qpos[:1], qpos[:steps]]).astype(np.float64)
    track.contacts = np.concatenate([track.ref_contacts[:1], contacts[:steps]]).astype(bool)
    track.error_mm = np.concatenate([[0.0], 1000.0 * error[:steps]])
    return track


def _library_tracks(library: Library, names: list[str] | None = None) -> list[Track]:
    names = names if names is not None else sorted(library.entries)
    return [reference_track(library.load(n), library.entries[n].split) for n in names]


def load_content(path: Path) -> Content:
    """Read what a path holds; one clear line (AmsError) for a path that holds none of them."""
    path = Path(path)
    if not path.exists():
        raise AmsError(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix != ".npz":
            raise AmsError(f"{path}: not a clip (.npz), library, evaluation or run folder")
        return Content("clip", path, [reference_track(load_clip(path))])
    if (path / MANIFEST).exists():
        return Content("library", path, _library_tracks(Library.open(path)))
    if (path / "metrics.json").exists() and (path / "per_motion.csv").exists():
        return _evaluation(path)
    if (path / "config.json").exists() and (path / "metrics.jsonl").exists():
        return _run(path)
    raise AmsError(f"{path}: not a clip (.npz), library, evaluation or run folder")


def _evaluation(path: Path) -> Content:
    summary = json.loads((path / "metrics.json").read_text())
    motions = Path(summary.get("motions", ""))
    if not (motions / MANIFEST).exists():
        raise AmsError(f"{path / 'metrics.json'}: its library {motions} is not there")
    library = Library.open(motions)
    rollouts = sorted((path / "rollouts").glob("*.npz"))
    notes = [] if rollouts else [f"{path} has no saved rollouts (`ams eval --save-rollouts`): "
                                 "references only"]
    names = [r.stem for r in rollouts if r.stem in library.entries] or None
    tracks = _library_tracks(library, names)
    for track in tracks:
        rollout = path / "rollouts" / f"{track.name}.npz"
        if rollout.exists():
            with_rollout(track, rollout)
    return Content("evaluation", path, tracks, notes=notes)


def _run(path: Path) -> Content:
    config = json.loads((path / "config.json").read_text())
    motions = Path(config.get("motions", ""))
    if (motions / MANIFEST).exists():
        library = Library.open(motions)
        names = sorted(n for n, e in library.entries.items() if e.split == "train")
        return Content("run", path, _library_tracks(library, names), run=path)
    return Content("run", path, [], run=path,
                   notes=[f"{path / 'config.json'}: its library {motions} is not there"])
