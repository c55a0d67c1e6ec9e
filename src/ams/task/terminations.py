"""Episode terminations (BeyondMimic's rules plus the paper's failure rule) and timeouts."""

from __future__ import annotations

import torch

from ams.task.config import TerminationConfig
from ams.task.context import StepContext

# Every rule, in the order ``terminations`` returns them (an episode's record packs which
# fired as bits in this order).
RULES = ("anchor_height", "anchor_tilt", "end_effector_height", "body_deviation", "fall",
         "joint_overrun", "swing_foot_contact")


def fired_bits(rules: dict[str, torch.Tensor]) -> torch.Tensor:
    """(N,) float: which rules fired, bit i for ``RULES[i]`` (exact in float32)."""
    bits = torch.stack([rules[name].float() for name in RULES], dim=-1)
    return bits @ torch.tensor([float(1 << i) for i in range(len(RULES))], device=bits.device)


def fired_names(bits: float) -> tuple[str, ...]:
    return tuple(name for i, name in enumerate(RULES) if int(bits) >> i & 1)


def terminations(ctx: StepContext, cfg: TerminationConfig, end_effectors: list[int],
                 joint_limits: torch.Tensor, scale: torch.Tensor | float = 1.0
                 ) -> dict[str, torch.Tensor]:
    """Each rule's (N,) bool; end_effectors index tracked bodies (feet and hands),
    joint_limits (J, 2) are the hard ones. ``scale`` widens the tracking thresholds (anchor
    height and tilt, end-effector height, body deviation) for a termination curriculum;
    the fall, joint-overrun and swing-foot-contact rules never move (a robot's guard does
    not, and a lifted foot on the floor is a contact, not a distance)."""
    # z of gravity in the anchor frame is −R[2, 2]; compare robot and reference.
    tilt = (ctx.anchor_rot[:, 2, 2] - ctx.ref_anchor_rot[:, 2, 2]).abs()
    joints = ctx.state.joint_pos
    overrun = torch.maximum(joint_limits[:, 0] - joints, joints - joint_limits[:, 1]).amax(-1)
    guard = float("inf") if cfg.joint_overrun is None else cfg.joint_overrun
    ee_dz = (ctx.body_pos[:, end_effectors, 2] - ctx.ref.body_pos_w[:, end_effectors, 2]).abs()
    synthetic = cfg.end_effector_height_synthetic
    ee_limit = cfg.end_effector_height if synthetic is None else torch.where(
        ctx.is_synthetic, synthetic, cfg.end_effector_height)[:, None]
    clear = float("inf") if cfg.swing_foot_contact is None else cfg.swing_foot_contact
    lifted = ~ctx.ref.contacts & (ctx.ref.foot_clearance > clear)
    return {
        "anchor_height": (ctx.anchor_pos[:, 2] - ctx.ref_anchor_pos[:, 2]).abs()
        > cfg.anchor_height * scale,
        "anchor_tilt": tilt > cfg.anchor_tilt * scale,
        "end_effector_height": (ee_dz > ee_limit * scale).any(-1),
        "body_deviation": ctx.body_deviation > cfg.mean_body_deviation * scale,
        "fall": ctx.state.body_pos_w[:, 0, 2] < cfg.fall_height,
        "joint_overrun": overrun > guard,
        "swing_foot_contact": (lifted & ctx.foot_contact).any(-1),
    }
