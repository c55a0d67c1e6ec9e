"""All clips of a library as one set of frame tensors, indexed by (motion, frame).

Clips are concatenated along time; a reference lookup is one gather. The policy runs at the
library's frame rate (50 Hz), so episodes advance one frame per policy step and never
interpolate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ams.errors import AmsError
from ams.motion.clip import Clip, standing_clip
from ams.robot import Robot
from ams.robot.floor import foot_clearance
from ams.robot.kinematics import forward_kinematics
from ams.task.feedforward import feedforward_offsets
from ams.task.rotations import quat_to_matrix


@dataclass
class ReferenceFrame:
    """Reference state of each environment at its current frame (tracked bodies only)."""

    joint_pos: torch.Tensor  # (N, J)
    joint_vel: torch.Tensor
    body_pos_w: torch.Tensor  # (N, Bt, 3)
    body_rot_w: torch.Tensor  # (N, Bt, 3, 3)
    body_lin_vel_w: torch.Tensor
    body_ang_vel_w: torch.Tensor
    com_w: torch.Tensor  # (N, 3)
    contacts: torch.Tensor  # (N, 2) bool
    foot_pos_w: torch.Tensor  # (N, 2, 3) reference sole sites
    foot_rot_w: torch.Tensor  # (N, 2, 3, 3)
    foot_clearance: torch.Tensor  # (N, 2) lowest point of each reference foot above the floor


class MotionBank:
    """Frames of every clip as tensors plus per-motion metadata."""

    def __init__(self, clips: list[Clip], robot: Robot, tracked_bodies: list[str],
                 fps: float, feedforward: bool = False):
        if not clips:
            raise AmsError("the motion library is empty")
        for clip in clips:
            if clip.robot != robot.name:
                raise AmsError(f"{clip.name}: made for {clip.robot}, the task uses {robot.name}")
            if abs(clip.fps - fps) > 1e-6:
                raise AmsError(f"{clip.name}: {clip.fps} fps, the policy runs at {fps} Hz; "
                               f"re-import with --fps {fps:g}")
        self.names = [c.name for c in clips]
        self.is_synthetic = torch.tensor([c.source == "synthetic" for c in clips])
        self.lengths = torch.tensor([c.frames for c in clips])
        self.starts = torch.cumsum(self.lengths, 0) - self.lengths
        index = [robot.body_index(b) for b in tracked_bodies]
        feet = [robot.body_index(b) for b in robot.foot_bodies]

        def cat(key: str, bodies: list[int] | None = None) -> torch.Tensor:
            arrays = [getattr(c, key) if bodies is None else getattr(c, key)[:, bodies]
                      for c in clips]
            return torch.from_numpy(np.concatenate(arrays).astype(np.float32))

        self.joint_pos = cat("joint_pos")
        self.joint_vel = cat("joint_vel")
        self.body_pos_w = cat("body_pos_w", index)
        self.body_rot_w = quat_to_matrix(cat("body_quat_w", index))
        self.body_lin_vel_w = cat("body_lin_vel_w", index)
        self.body_ang_vel_w = cat("body_ang_vel_w", index)
        self.root_pos_w = cat("body_pos_w", [0])[:, 0]
        self.root_quat_w = cat("body_quat_w", [0])[:, 0]
        self.root_lin_vel_w = cat("body_lin_vel_w", [0])[:, 0]
        self.root_ang_vel_w = cat("body_ang_vel_w", [0])[:, 0]
        self.foot_rot_w = quat_to_matrix(cat("body_quat_w", feet))
        self.contacts = torch.from_numpy(np.concatenate([c.contacts for c in clips]))
        self.foot_clearance = torch.from_numpy(np.concatenate(
            [foot_clearance(robot, c.body_pos_w, c.body_quat_w) for c in clips]
        ).astype(np.float32))
        kin = [forward_kinematics(robot, c.root_pos, c.root_quat, c.joint_pos) for c in clips]
        self.com_w = torch.from_numpy(np.concatenate([k.com for k in kin]).astype(np.float32))
        self.foot_pos_w = torch.from_numpy(
            np.concatenate([k.foot_pos for k in kin]).astype(np.float32))
        # PD target offsets that supply each frame's inverse-dynamics torques (feedforward.py);
        # built only for the "feedforward" action offset.
        self.feedforward = torch.from_numpy(np.concatenate(
            [feedforward_offsets(robot, c) for c in clips]).astype(np.float32)) \
            if feedforward else None
        self._pack()

    @property
    def num_motions(self) -> int:
        return len(self.names)

    def to(self, device: torch.device) -> MotionBank:
        """Every frame tensor and per-motion table moved to ``device`` (in place)."""
        for name, value in list(vars(self).items()):
            if isinstance(value, torch.Tensor):
                setattr(self, name, value.to(device))
        return self

    def start_frame(self, motion: torch.Tensor, uniform_bin: torch.Tensor,
                    uniform_frame: torch.Tensor, bin_probs: torch.Tensor, bin_frames: int
                    ) -> torch.Tensor:
        """A start frame per row: a bin of ``bin_frames`` frames drawn by ``bin_probs``
        (M, B) of the row's motion, then a frame uniformly within it (draws in [0, 1)).
        One bin per motion (B = 1, bin_frames ≥ the longest clip) is uniform over the clip;
        a clip's last frame never starts an episode."""
        rows = bin_probs[motion]
        cdf = rows.cumsum(-1)
        target = (uniform_bin * cdf[:, -1]).unsqueeze(-1)
        chosen = torch.searchsorted(cdf, target).squeeze(-1).clamp(max=rows.shape[1] - 1)
        last = self.lengths[motion] - 1
        low = torch.minimum(chosen * bin_frames, last - 1)
        high = torch.minimum(low + bin_frames, last)
        return low + (uniform_frame * (high - low).float()).long()

    def flat_index(self, motion: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
        last = self.lengths[motion] - 1
        return self.starts[motion] + torch.minimum(frame.clamp(min=0), last)

    def _pack(self) -> None:
        """All per-frame fields side by side in one (F, D) tensor: a lookup is one gather
        plus views (at laptop batch sizes each indexing op costs ~10 µs)."""
        fields = [(name, getattr(self, name)) for name in self._FIELDS]
        frames = fields[0][1].shape[0]
        self._layout = []
        columns, offset = [], 0
        for name, value in fields:
            flat = value.reshape(frames, -1).float()
            self._layout.append((name, offset, flat.shape[1], value.shape[1:]))
            columns.append(flat)
            offset += flat.shape[1]
        self._packed = torch.cat(columns, dim=1).contiguous()

    _FIELDS = ("joint_pos", "joint_vel", "body_pos_w", "body_rot_w", "body_lin_vel_w",
               "body_ang_vel_w", "com_w", "contacts", "foot_pos_w", "foot_rot_w", "foot_clearance")

    def frame(self, motion: torch.Tensor, frame: torch.Tensor) -> ReferenceFrame:
        i = self.flat_index(motion, frame)
        if torch.compiler.is_compiling():
            # Compiled, gathers fuse; walking the packed layout would put a guard on every
            # entry of it, checked on every call.
            return ReferenceFrame(**{name: getattr(self, name)[i] for name in self._FIELDS})
        rows = self._packed[i]
        n = rows.shape[0]
        values = {name: rows[:, start:start + width].view(n, *shape)
                  for name, start, width, shape in self._layout}
        values["contacts"] = values["contacts"] > 0.5
        return ReferenceFrame(**values)


def standing_reference(robot: Robot, seconds: float = 10.0, fps: float = 50.0) -> Clip:
    """A clip of the default standing pose: a reference that needs no user library."""
    return standing_clip(robot, seconds, fps)
