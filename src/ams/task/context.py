"""Quantities every observation, reward and termination of one step shares, computed once."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ams.sim.backend import SimState
from ams.task.motions import ReferenceFrame
from ams.task.rotations import compose, compose_transposed, rotate, yaw_matrix


@dataclass
class StepContext:
    """Robot and reference at the current frame, tracked bodies only."""

    state: SimState
    ref: ReferenceFrame
    body_pos: torch.Tensor  # (N, Bt, 3) robot
    body_rot: torch.Tensor  # (N, Bt, 3, 3)
    body_lin_vel: torch.Tensor
    body_ang_vel: torch.Tensor
    ref_body_pos_rel: torch.Tensor  # reference bodies moved to the robot's anchor
    ref_body_rot_rel: torch.Tensor
    anchor: int  # index of the anchor among tracked bodies
    feet: list[int]  # indices of the two foot bodies among all bodies
    foot_pos: torch.Tensor  # (N, 2, 3) robot sole points
    foot_vel: torch.Tensor  # (N, 2, 3)
    foot_rot: torch.Tensor  # (N, 2, 3, 3)
    sole_pos: torch.Tensor  # (N, 2, 3) centres of the physical soles (ams.robot.support)
    sole_half: torch.Tensor  # (2,) half-size of a sole along the foot's x and y
    foot_contact: torch.Tensor  # (N, 2) bool from contact forces
    actions: torch.Tensor
    last_actions: torch.Tensor
    is_synthetic: torch.Tensor  # (N,) bool
    # (N,) mean world-frame distance of the tracked bodies from the reference: the paper's
    # failure measure, used by terminations and episode statistics alike.
    body_deviation: torch.Tensor

    @property
    def anchor_pos(self) -> torch.Tensor:
        return self.body_pos[:, self.anchor]

    @property
    def anchor_rot(self) -> torch.Tensor:
        return self.body_rot[:, self.anchor]

    @property
    def ref_anchor_pos(self) -> torch.Tensor:
        return self.ref.body_pos_w[:, self.anchor]

    @property
    def ref_anchor_rot(self) -> torch.Tensor:
        return self.ref.body_rot_w[:, self.anchor]

    @property
    def root_rot(self) -> torch.Tensor:
        return self.state.body_rot_w[:, 0]


def relative_reference(ref: ReferenceFrame, anchor: int, robot_anchor_pos: torch.Tensor,
                       robot_anchor_rot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reference bodies re-anchored at the robot (its xy, the reference's z, yaw offset
    removed), BeyondMimic's body-tracking frame: drift in heading or place is not an error
    of the limbs."""
    ref_anchor_pos = ref.body_pos_w[:, anchor]
    ref_anchor_rot = ref.body_rot_w[:, anchor]
    delta_pos = torch.cat([robot_anchor_pos[:, :2], ref_anchor_pos[:, 2:]], dim=-1)
    delta_rot = yaw_matrix(compose_transposed(robot_anchor_rot, ref_anchor_rot))[:, None]
    pos = delta_pos[:, None] + rotate(delta_rot, ref.body_pos_w - ref_anchor_pos[:, None])
    return pos, compose(delta_rot, ref.body_rot_w)


def in_frame(pos: torch.Tensor, rot: torch.Tensor, frame_pos: torch.Tensor,
             frame_rot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Points (N, K, 3) and rotations (N, K, 3, 3) expressed in frames (N, 3), (N, 3, 3)."""
    inverse = frame_rot.transpose(-1, -2)[:, None]
    return rotate(inverse, pos - frame_pos[:, None]), compose(inverse, rot)
