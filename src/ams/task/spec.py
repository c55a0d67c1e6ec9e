"""The step's constant spec: everything the kernels read besides the changing tensors,
derived once per environment from the task config, the robot, the clips and the backend.

Kept apart from the env so the env's constructor only wires parts together, and the
kernels (task/kernels.py) can be called, and tested, on a spec alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from ams.robot import Robot
from ams.robot.dynamics import GRAVITY
from ams.robot.g1 import soft_limits
from ams.robot.support import sole
from ams.sim.backend import SimState
from ams.task.config import RewardTerm, TaskConfig
from ams.task.motions import MotionBank
from ams.task.rewards import REWARD_TERMS


@dataclass(frozen=True, eq=False)
class StepSpec:
    """What a step's maths needs besides the changing tensors; built once per env."""

    cfg: TaskConfig
    bank: MotionBank
    state_from: Callable[[tuple[torch.Tensor, ...]], SimState]  # the backend's buffer view
    body_index: torch.Tensor  # tracked bodies among all bodies
    anchor: int
    feet: tuple[int, ...]
    foot_sites_local: torch.Tensor
    sole_centre_local: torch.Tensor  # (3,) sole centre in the foot body frame
    sole_half: torch.Tensor  # (2,)
    end_effectors: tuple[int, ...]
    default_joint_pos: torch.Tensor
    action_scale: torch.Tensor
    joint_limits: torch.Tensor
    soft_limits: torch.Tensor
    weight_n: float
    step_dt: float
    max_episode_steps: int
    terms: tuple[RewardTerm, ...]
    groups: dict[str, torch.Tensor]  # group averaging weights (G, Bt)
    shares: dict[str, torch.Tensor]  # each tracking term's per-group share of its reward
    future_steps: torch.Tensor
    student_future_steps: torch.Tensor  # (K,) long; K = 0: the current frame only
    delayed: bool  # an action queue longer than one step
    randomized: bool

    def initial_sigma(self) -> dict[str, torch.Tensor]:
        """Each tracking term's (motions, groups) σ table at the config's value."""
        return {t.name: torch.full((self.bank.num_motions, len(self.shares[t.name])), t.sigma)
                for t in self.terms if t.sigma is not None}


def tracked_bodies(robot: Robot) -> list[str]:
    """BeyondMimic's 14 tracked bodies; the hand is the last wrist link of the variant."""
    def hand(side: str) -> str:
        return [b for b in robot.body_names if b.startswith(f"{side}_wrist")][-1]

    names = ["pelvis"]
    for side in ("left", "right"):
        names += [f"{side}_hip_roll_link", f"{side}_knee_link", f"{side}_ankle_roll_link"]
    names.append("torso_link")
    for side in ("left", "right"):
        names += [f"{side}_shoulder_roll_link", f"{side}_elbow_link", hand(side)]
    return names


def body_group_masks(bodies: list[str]) -> dict[str, torch.Tensor]:
    """0/1 masks (G, Bt) of the body-part groups a tracking error is split by."""
    lower = torch.tensor([b == "pelvis" or any(k in b for k in ("hip", "knee", "ankle"))
                          for b in bodies], dtype=torch.float32)
    return {"body": torch.stack([lower, 1 - lower]), "lower": lower[None],
            "upper": (1 - lower)[None], "one": torch.ones(1, len(bodies))}


def build_spec(cfg: TaskConfig, robot: Robot, bank: MotionBank, bodies: list[str],
               state_from: Callable[[tuple[torch.Tensor, ...]], SimState], step_dt: float,
               delayed: bool, randomized: bool) -> StepSpec:
    """The spec of an environment tracking ``bank`` with ``bodies`` on ``robot``."""
    def f32(values: object) -> torch.Tensor:
        return torch.tensor(np.asarray(values), dtype=torch.float32)

    masks = body_group_masks(bodies)
    terms = tuple(t for t in cfg.rewards if not (t.prior and cfg.balance_scope == "none"))
    # Group means for the error functions; each tracking term's group shares f_g.
    shares = {}
    for t in terms:
        if t.sigma is not None:
            mask = masks[REWARD_TERMS[t.name].group]
            shares[t.name] = mask.sum(1) / mask.sum()
    model = robot.model
    foot_sole = sole(robot)
    return StepSpec(
        cfg=cfg, bank=bank, state_from=state_from,
        body_index=torch.tensor([robot.body_index(b) for b in bodies]),
        anchor=bodies.index(cfg.command.anchor_body),
        feet=tuple(robot.body_index(b) for b in robot.foot_bodies),
        foot_sites_local=f32(np.stack([model.site(s).pos for s in robot.foot_sites])),
        sole_centre_local=f32(foot_sole.centre), sole_half=f32(foot_sole.half_size),
        end_effectors=tuple(i for i, b in enumerate(bodies) if "ankle" in b or "wrist" in b),
        default_joint_pos=f32(robot.default_joint_pos),
        action_scale=f32(cfg.command.action_scale * robot.effort_limit / robot.kp),
        joint_limits=f32(robot.joint_limits),
        soft_limits=f32(soft_limits(robot.joint_limits, cfg.command.soft_limit_factor)),
        weight_n=float(robot.mass_kg * GRAVITY), step_dt=step_dt,
        max_episode_steps=int(round(cfg.command.max_episode_s / step_dt)), terms=terms,
        groups={k: m / m.sum(dim=1, keepdim=True) for k, m in masks.items()},
        shares=shares, future_steps=torch.tensor(cfg.command.future_steps),
        student_future_steps=torch.tensor(cfg.observations.student_future_steps,
                                          dtype=torch.long),
        delayed=delayed, randomized=randomized)
