"""The tracking task's per-step maths as pure functions of tensors and one constant spec.

Every call of a `torch.compile`d function first checks guards on everything it reads; a
method reading `self.cfg.…`, `self.bank.…` and `self.info` paid ~0.2 ms of guard checks
per call at laptop sizes, as much as the fused maths itself. These kernels read only their
tensor arguments and the frozen :class:`StepSpec`, so guards stay few, and the eager and
compiled paths run the very same code.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ams.robot.dynamics import GRAVITY
from ams.sim.backend import SimState
from ams.task import observations as obs
from ams.task.config import RewardTerm, TaskConfig
from ams.task.context import StepContext, relative_reference
from ams.task.motions import MotionBank
from ams.task.rewards import PENALTIES, TRACKING
from ams.task.rotations import quat_to_matrix, rotate, rotate_inverse, rotation_vector
from ams.task.terminations import terminations

ASSIST_GYRATION_M = 0.1  # nominal radius of gyration that turns rotation gains into torque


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
    delayed: bool  # an action queue longer than one step
    randomized: bool


@dataclass
class Evaluation:
    """Everything one step produces after the physics, before any reset."""

    context: StepContext | None  # only when asked for: returning it costs ~40 tensors a step
    rewards: torch.Tensor
    terms: dict[str, torch.Tensor]
    errors: dict[str, torch.Tensor]
    rules: dict[str, torch.Tensor]
    terminated: torch.Tensor
    time_out: torch.Tensor  # timed out without terminating (a truncation, for bootstrapping)
    dones: torch.Tensor
    term_means: torch.Tensor  # (T,) each term's mean over environments, in `terms` order
    errors_packed: torch.Tensor  # (N, ΣG) the `errors` side by side, for cheap logging
    finished: torch.Tensor  # (N, 6) motion, failed, error sum, error max, steps, last frame
    restarted: tuple[torch.Tensor, ...]  # `restart` of the done rows
    episode_step: torch.Tensor  # after the step, 0 where reset


def context(spec: StepSpec, raw: tuple[torch.Tensor, ...], motion: torch.Tensor,
            frame: torch.Tensor, actions: torch.Tensor, last_actions: torch.Tensor
            ) -> StepContext:
    state = spec.state_from(raw)
    ref = spec.bank.frame(motion, frame)
    b = spec.body_index
    feet = list(spec.feet)
    body_pos, body_rot = state.body_pos_w[:, b], state.body_rot_w[:, b]
    ref_pos, ref_rot = relative_reference(ref, spec.anchor, body_pos[:, spec.anchor],
                                          body_rot[:, spec.anchor])
    foot_rot = state.body_rot_w[:, feet]
    foot_pos = state.body_pos_w[:, feet] + rotate(foot_rot, spec.foot_sites_local)
    return StepContext(
        state=state, ref=ref, body_pos=body_pos, body_rot=body_rot,
        body_lin_vel=state.body_lin_vel_w[:, b], body_ang_vel=state.body_ang_vel_w[:, b],
        ref_body_pos_rel=ref_pos, ref_body_rot_rel=ref_rot, anchor=spec.anchor,
        feet=feet, foot_pos=foot_pos, foot_vel=state.body_lin_vel_w[:, feet],
        foot_rot=foot_rot,
        sole_pos=state.body_pos_w[:, feet] + rotate(foot_rot, spec.sole_centre_local),
        sole_half=spec.sole_half,
        foot_contact=state.contact_force[:, feet] > spec.cfg.observations.contact_threshold_n,
        actions=actions, last_actions=last_actions,
        is_synthetic=spec.bank.is_synthetic[motion],
        body_deviation=(body_pos - ref.body_pos_w).norm(dim=-1).mean(-1),
    )


def action_base(spec: StepSpec, motion: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
    """What a zero action commands: the default pose, or the reference's joints at the
    frame this step moves to (plus, for "feedforward", the offset that supplies that
    frame's inverse-dynamics torques)."""
    mode = spec.cfg.command.action_offset
    if mode == "default":
        return spec.default_joint_pos.expand(motion.shape[0], -1)
    i = spec.bank.flat_index(motion, frame + 1)
    if mode == "feedforward":
        return spec.bank.joint_pos[i] + spec.bank.feedforward[i]
    return spec.bank.joint_pos[i]


def joint_targets(spec: StepSpec, actions: torch.Tensor, queue: torch.Tensor,
                  delay: torch.Tensor, joint_offset: torch.Tensor, motion: torch.Tensor,
                  frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Actions → PD targets through the per-env action delay and calibration offset;
    returns (targets, the clipped actions, the new action queue)."""
    clip = spec.cfg.command.action_clip
    actions = actions.float().clamp(-clip, clip)
    queue = torch.cat([actions[None], queue[:-1]])
    applied = queue[delay, torch.arange(actions.shape[0])] if spec.delayed else actions
    base = action_base(spec, motion, frame)
    if spec.randomized:
        base = base + joint_offset
    return base + spec.action_scale * applied, actions, queue


def assist_wrench(spec: StepSpec, raw: tuple[torch.Tensor, ...], motion: torch.Tensor,
                  frame: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """(N, 6) world force and torque on the pelvis pulling it towards the reference root
    of the frame this step moves to, times ``scale`` (the assist curriculum)."""
    cfg = spec.cfg.assist
    assert cfg is not None
    state = spec.state_from(raw)
    i = spec.bank.flat_index(motion, frame + 1)
    bank = spec.bank
    mass = spec.weight_n / GRAVITY
    inertia = mass * ASSIST_GYRATION_M ** 2
    force = mass * (cfg.position_gain * (bank.root_pos_w[i] - state.body_pos_w[:, 0])
                    + cfg.position_damping * (bank.root_lin_vel_w[i]
                                              - state.body_lin_vel_w[:, 0]))
    rot_ref = quat_to_matrix(bank.root_quat_w[i])
    error = rotation_vector(rot_ref @ state.body_rot_w[:, 0].transpose(-1, -2))
    torque = inertia * (cfg.rotation_gain * error + cfg.rotation_damping * (
        bank.root_ang_vel_w[i] - state.body_ang_vel_w[:, 0]))
    return torch.cat([force, torque], dim=-1) * scale


def rewards(spec: StepSpec, ctx: StepContext, terminated: torch.Tensor,
            sigma: dict[str, torch.Tensor], motion: torch.Tensor
            ) -> tuple[torch.Tensor, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The preset's weighted terms, their sum and each tracking term's (N, G) errors."""
    n = motion.shape[0]
    prior_mask = ctx.is_synthetic.float() if spec.cfg.balance_scope == "synthetic" \
        else torch.ones(n)
    extra = {"soft_limits": spec.soft_limits, "terminated": terminated,
             "contact_threshold": spec.cfg.observations.contact_threshold_n}
    total = torch.zeros(n)
    terms, errors = {}, {}
    for term in spec.terms:
        if term.sigma is not None:
            err = TRACKING[term.name](ctx, spec.groups)
            value = (spec.shares[term.name] * torch.exp(-err / sigma[term.name][motion])).sum(-1)
            errors[term.name] = err
        else:
            value = PENALTIES[term.name](ctx, extra)
        if term.prior:
            value = value * prior_mask
        weighted = term.weight * spec.step_dt * value
        terms[term.name] = weighted
        total = total + weighted
    return total, terms, errors


def observations(spec: StepSpec, ctx: StepContext, motion: torch.Tensor, frame: torch.Tensor,
                 history: torch.Tensor, fresh: torch.Tensor, randomization: torch.Tensor
                 ) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Teacher and student observations and the new history: rolled by one step, or, where
    ``fresh`` (a new episode), the first proprioception repeated."""
    prop = obs.proprioception(ctx, spec.default_joint_pos)
    rolled = torch.cat([history[:, 1:], prop[:, None]], dim=1)
    history = torch.where(fresh[:, None, None], prop[:, None].expand_as(rolled), rolled)
    future_frame = frame[:, None] + spec.future_steps
    i = spec.bank.flat_index(motion[:, None].expand_as(future_frame), future_frame)
    teacher = obs.teacher(
        ctx, spec.default_joint_pos, spec.bank.joint_pos[i],
        spec.bank.body_pos_w[i, spec.anchor], spec.bank.body_rot_w[i, spec.anchor],
        randomization, spec.weight_n)
    student = torch.cat([history.reshape(history.shape[0], -1), obs.reference_relative(ctx)],
                        dim=-1)
    return {"teacher": teacher, "student": student}, history


def evaluate(spec: StepSpec, raw: tuple[torch.Tensor, ...], motion: torch.Tensor,
             frame: torch.Tensor, episode_step: torch.Tensor, actions: torch.Tensor,
             last_actions: torch.Tensor, queue: torch.Tensor, sigma: dict[str, torch.Tensor],
             termination_scale: torch.Tensor, error_sum: torch.Tensor,
             error_max: torch.Tensor, proposal: torch.Tensor, start_probs: torch.Tensor,
             start_bin_frames: int, draws: torch.Tensor, keep_context: bool = False
             ) -> Evaluation:
    """One step after the physics, ``frame`` and ``episode_step`` being those it started
    from: context, terminations, timeouts, rewards, the finished episodes' statistics, and
    the restart of the finished environments (reference state initialisation on motion
    ``proposal`` at a frame drawn by the start bins ``start_probs``, from ``draws``
    (N, 4 + J) uniform in [0, 1)). Every row
    is computed at fixed shapes; the caller resets the done rows in the simulator.
    Observations come after that (`observe`): with ~1 s episodes most steps reset some
    environment, and observing before the resets would be done twice."""
    frame, episode_step = frame + 1, episode_step + 1
    ctx = context(spec, raw, motion, frame, actions, last_actions)
    rules = terminations(ctx, spec.cfg.terminations, list(spec.end_effectors),
                         termination_scale)
    terminated = torch.stack(list(rules.values())).any(0)
    time_out = (frame >= spec.bank.lengths[motion] - 1) | (episode_step >= spec.max_episode_steps)
    dones = terminated | time_out
    total, terms, errors = rewards(spec, ctx, terminated, sigma, motion)
    error_sum = error_sum + ctx.body_deviation
    error_max = torch.maximum(error_max, ctx.body_deviation)
    finished = torch.stack([motion.float(), terminated.float(), error_sum, error_max,
                            episode_step.float(), frame.float()], dim=1)
    start = spec.bank.start_frame(proposal, draws[:, 0], draws[:, 1], start_probs,
                                  start_bin_frames)
    restarted = restart(spec, dones, proposal, start,
                        draws[:, 2:], motion, frame, actions, last_actions, queue, error_sum,
                        error_max)
    return Evaluation(
        context=ctx if keep_context else None, rewards=total, terms=terms, errors=errors,
        rules=rules, terminated=terminated, time_out=time_out & ~terminated, dones=dones,
        term_means=torch.stack([value.mean() for value in terms.values()]),
        errors_packed=torch.cat([*errors.values(), total.new_zeros(total.shape[0], 0)], dim=1),
        finished=finished,
        restarted=restarted,
        episode_step=torch.where(dones, torch.zeros_like(episode_step), episode_step))


def observe(spec: StepSpec, raw: tuple[torch.Tensor, ...], motion: torch.Tensor,
            frame: torch.Tensor, actions: torch.Tensor, last_actions: torch.Tensor,
            history: torch.Tensor, fresh: torch.Tensor, randomization: torch.Tensor
            ) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Observations of the current state and the new history (``fresh`` marks the
    environments that have just been reset)."""
    ctx = context(spec, raw, motion, frame, actions, last_actions)
    return observations(spec, ctx, motion, frame, history, fresh, randomization)


def restart(spec: StepSpec, fresh: torch.Tensor, new_motion: torch.Tensor,
            new_frame: torch.Tensor, uniform: torch.Tensor, motion: torch.Tensor,
            frame: torch.Tensor, actions: torch.Tensor, last_actions: torch.Tensor,
            queue: torch.Tensor, error_sum: torch.Tensor, error_max: torch.Tensor
            ) -> tuple[torch.Tensor, ...]:
    """Reference state initialisation of the ``fresh`` environments: the reference's root
    and joints at (new_motion, new_frame), with noise from ``uniform`` draws in [0, 1)
    mapped to [-1, 1] and scaled by the config on root xy (columns 0-1) and joints (the
    rest), and their episode buffers
    cleared. Returns (qpos, qvel) for every row (float64, MuJoCo's order; the caller passes
    on the fresh rows) and the updated motion, frame, actions, last actions, action queue
    and error statistics."""
    cmd = spec.cfg.command
    bank = spec.bank
    noise = 2 * uniform - 1
    i = bank.flat_index(new_motion, new_frame)
    root_pos = bank.root_pos_w[i] + torch.nn.functional.pad(
        cmd.init_root_noise * noise[:, :2], (0, 1))
    root_quat = bank.root_quat_w[i]
    joints = bank.joint_pos[i] + cmd.init_joint_noise * noise[:, 2:]
    joints = torch.minimum(torch.maximum(joints, spec.joint_limits[:, 0]),
                           spec.joint_limits[:, 1])
    qpos = torch.cat([root_pos, root_quat, joints], dim=1).double()
    ang_local = rotate_inverse(quat_to_matrix(root_quat), bank.root_ang_vel_w[i])
    qvel = torch.cat([bank.root_lin_vel_w[i], ang_local, bank.joint_vel[i]], dim=1).double()
    keep = (~fresh).float()
    return (qpos, qvel, torch.where(fresh, new_motion, motion),
            torch.where(fresh, new_frame, frame), actions * keep[:, None],
            last_actions * keep[:, None], queue * keep[None, :, None], error_sum * keep,
            error_max * keep)
