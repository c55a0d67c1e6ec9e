"""Reward terms, each a small pure function of the step context.

Tracking terms return a squared error per body-part group, err (N, G); the task turns it
into Σ_g f_g·exp(−err_g/σ_{m,g}) with σ looked up per motion m and group g (adaptive reward
shaping moves σ), f_g the share of tracked bodies in group g. Penalties return a value (N,).
Every term is multiplied by its weight and the policy period (as mjlab does).

| term | err or value |
|---|---|
| anchor_pos | ‖p_a − p̂_a‖² of the anchor (torso), world frame |
| anchor_ori | angle(q_a, q̂_a)² |
| body_pos | mean_b ‖p_b − p̂_b‖², reference re-anchored at the robot (xy, yaw) |
| body_ori | mean_b angle(q_b, q̂_b)², re-anchored |
| body_lin_vel / body_ang_vel | mean_b ‖v_b − v̂_b‖², world frame |
| joint_pos / joint_vel | mean_j (q_j − q̂_j)² |
| body_pos_lower / _upper | body_pos on the legs / on the torso and arms only |
| com_support | d², d the CoM ground point's distance to the support region (below) |
| com_alignment | ‖(c − s) − (ĉ − ŝ)‖², c the CoM ground point, s the reference-down soles |
| contact_consistency | 1 − mean_f |c_f − ĉ_f| (contact from force > 1 N) |
| action_rate | ‖a_t − a_{t−1}‖² |
| joint_limit | Σ_j distance outside 90 % of the joint range |
| undesired_contacts | number of non-foot bodies touching anything (> 1 N) |
| slippage | Σ_f ‖v_f,xy‖ while in contact |
| termination | 1 on a non-timeout termination |

The support region is made of the feet the reference has in contact: per foot the physical
sole (ams.robot.support: the extent of the foot's collision geoms, the same rectangle the
generator and its validation use) and, in double support, the convex hull of both; one
distance function (ams.robot.support) serves the reward and the offline checks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from ams.robot.support import sole_corners, support_polygon_distance
from ams.task.context import StepContext
from ams.task.rotations import angle_between


def _grouped(per_body: torch.Tensor, groups: torch.Tensor) -> torch.Tensor:
    """(N, Bt) per-body errors → (N, G) group means; ``groups`` (G, Bt) holds each group's
    averaging weights (its 0/1 mask divided by its size)."""
    return (per_body.unsqueeze(-2) * groups).sum(-1)  # elementwise: fuses when compiled


ErrorFn = Callable[[StepContext, dict[str, torch.Tensor]], torch.Tensor]
PenaltyFn = Callable[[StepContext, dict[str, Any]], torch.Tensor]  # tensors and numbers


def anchor_pos(ctx: StepContext, groups: dict) -> torch.Tensor:
    return (ctx.anchor_pos - ctx.ref_anchor_pos).pow(2).sum(-1, keepdim=True)


def anchor_ori(ctx: StepContext, groups: dict) -> torch.Tensor:
    return angle_between(ctx.anchor_rot, ctx.ref_anchor_rot).pow(2)[:, None]


def body_pos(ctx: StepContext, groups: dict) -> torch.Tensor:
    return _grouped((ctx.body_pos - ctx.ref_body_pos_rel).pow(2).sum(-1), groups["body"])


def body_pos_lower(ctx: StepContext, groups: dict) -> torch.Tensor:
    return _grouped((ctx.body_pos - ctx.ref_body_pos_rel).pow(2).sum(-1), groups["lower"])


def body_pos_upper(ctx: StepContext, groups: dict) -> torch.Tensor:
    return _grouped((ctx.body_pos - ctx.ref_body_pos_rel).pow(2).sum(-1), groups["upper"])


def body_ori(ctx: StepContext, groups: dict) -> torch.Tensor:
    return _grouped(angle_between(ctx.body_rot, ctx.ref_body_rot_rel).pow(2), groups["body"])


def body_lin_vel(ctx: StepContext, groups: dict) -> torch.Tensor:
    return _grouped((ctx.body_lin_vel - ctx.ref.body_lin_vel_w).pow(2).sum(-1), groups["body"])


def body_ang_vel(ctx: StepContext, groups: dict) -> torch.Tensor:
    return _grouped((ctx.body_ang_vel - ctx.ref.body_ang_vel_w).pow(2).sum(-1), groups["body"])


def joint_pos(ctx: StepContext, groups: dict) -> torch.Tensor:
    return (ctx.state.joint_pos - ctx.ref.joint_pos).pow(2).mean(-1, keepdim=True)


def joint_vel(ctx: StepContext, groups: dict) -> torch.Tensor:
    return (ctx.state.joint_vel - ctx.ref.joint_vel).pow(2).mean(-1, keepdim=True)


def com_support(ctx: StepContext, groups: dict) -> torch.Tensor:
    corners = sole_corners(ctx.sole_pos, ctx.foot_rot, ctx.sole_half)
    support = ctx.ref.contacts
    d = support_polygon_distance(ctx.state.com_w[:, :2], corners, support)
    d = torch.where(support.any(-1), d, torch.zeros_like(d))  # flight: no support to miss
    return d.pow(2)[:, None]


def com_alignment(ctx: StepContext, groups: dict) -> torch.Tensor:
    """The CoM where the reference has it relative to the feet it stands on: inside the
    support region is not enough on a 6 cm wide sole (com_support is flat there), and a CoM
    that lags the reference's shift onto the stance foot tips the robot once the other foot
    lifts. Relative to the soles, so drifting on the floor costs nothing here."""
    down = ctx.ref.contacts.float()  # (N, 2)
    count = down.sum(-1, keepdim=True).clamp(min=1.0)
    robot = (ctx.foot_pos[..., :2] * down[..., None]).sum(1) / count  # sole sites, as ref
    ref = (ctx.ref.foot_pos_w[..., :2] * down[..., None]).sum(1) / count
    offset = (ctx.state.com_w[:, :2] - robot) - (ctx.ref.com_w[:, :2] - ref)
    err = offset.pow(2).sum(-1)
    return torch.where(down.sum(-1) > 0, err, torch.zeros_like(err))[:, None]


def contact_consistency(ctx: StepContext, extra: dict) -> torch.Tensor:
    return 1.0 - (ctx.foot_contact.float() - ctx.ref.contacts.float()).abs().mean(-1)


def action_rate(ctx: StepContext, extra: dict) -> torch.Tensor:
    return (ctx.actions - ctx.last_actions).pow(2).sum(-1)


def joint_limit(ctx: StepContext, extra: dict) -> torch.Tensor:
    low, high = extra["soft_limits"].unbind(-1)
    q = ctx.state.joint_pos
    return (torch.clamp(low - q, min=0.0) + torch.clamp(q - high, min=0.0)).sum(-1)


def undesired_contacts(ctx: StepContext, extra: dict) -> torch.Tensor:
    force = ctx.state.contact_force.clone()
    force[:, ctx.feet] = 0.0
    return (force > extra["contact_threshold"]).float().sum(-1)


def slippage(ctx: StepContext, extra: dict) -> torch.Tensor:
    return (ctx.foot_vel[..., :2].norm(dim=-1) * ctx.foot_contact.float()).sum(-1)


def termination(ctx: StepContext, extra: dict) -> torch.Tensor:
    return extra["terminated"].float()


@dataclass(frozen=True)
class TermFunction:
    """A reward term's one declaration: its function, whether it is a tracking term
    (an error fed through exp(−err/σ), with a σ table adapted per motion) or a penalty, and
    the body-part group its error is split by (the σ table has one column per group)."""

    fn: ErrorFn | PenaltyFn
    tracking: bool
    group: str = "one"  # ams.task.env's masks: "one", "body" (lower, upper), "lower", "upper"


def _tracking(fn: ErrorFn, group: str = "one") -> TermFunction:
    return TermFunction(fn, tracking=True, group=group)


def _penalty(fn: PenaltyFn) -> TermFunction:
    return TermFunction(fn, tracking=False)


REWARD_TERMS: dict[str, TermFunction] = {
    "anchor_pos": _tracking(anchor_pos), "anchor_ori": _tracking(anchor_ori),
    "body_pos": _tracking(body_pos, "body"), "body_ori": _tracking(body_ori, "body"),
    "body_pos_lower": _tracking(body_pos_lower, "lower"),
    "body_pos_upper": _tracking(body_pos_upper, "upper"),
    "body_lin_vel": _tracking(body_lin_vel, "body"),
    "body_ang_vel": _tracking(body_ang_vel, "body"),
    "joint_pos": _tracking(joint_pos), "joint_vel": _tracking(joint_vel),
    "com_support": _tracking(com_support), "com_alignment": _tracking(com_alignment),
    "contact_consistency": _penalty(contact_consistency), "action_rate": _penalty(action_rate),
    "joint_limit": _penalty(joint_limit), "undesired_contacts": _penalty(undesired_contacts),
    "slippage": _penalty(slippage), "termination": _penalty(termination),
}


def check_terms(terms) -> None:
    """Every configured term exists, tracking terms with a sigma and penalties without."""
    from ams.errors import AmsError
    from ams.task.config import check_choice

    for term in terms:
        check_choice("reward term", term.name, tuple(REWARD_TERMS))
        tracking = REWARD_TERMS[term.name].tracking
        if tracking != (term.sigma is not None):
            raise AmsError(f"reward term {term.name}: " + (
                "a tracking term needs a sigma" if tracking else "a penalty takes no sigma"))
