"""The tracking task's per-step maths as pure functions of tensors and one constant spec.

Every call of a `torch.compile`d function first checks guards on everything it reads; a
method reading `self.cfg.…`, `self.bank.…` and `self.info` paid ~0.2 ms of guard checks
per call at laptop sizes, as much as the fused maths itself. These kernels read only their
arguments (tensors, the episode state, the adaptive state) and the frozen
:class:`StepSpec`, so guards stay few, and the eager and compiled paths run the very same
code. Nothing crosses this module's boundary as a positional tuple: each kernel takes and
returns named structures (task/episode.py's :class:`EpisodeState` among them), and returns
a new episode state rather than changing one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import torch

from ams.robot.dynamics import GRAVITY
from ams.task import observations as obs
from ams.task.adaptive import AdaptiveState
from ams.task.context import StepContext, relative_reference
from ams.task.episode import EpisodeState
from ams.task.rewards import REWARD_TERMS
from ams.task.rotations import quat_to_matrix, rotate, rotate_inverse, rotation_vector
from ams.task.spec import StepSpec
from ams.task.terminations import fired_bits, terminations

ASSIST_GYRATION_M = 0.1  # nominal radius of gyration that turns rotation gains into torque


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
    restart: Restart  # the done rows restarted (the others as the step left them)


@dataclass
class Restart:
    """Reference state initialisation of some rows: their simulator state and the episode."""

    qpos: torch.Tensor  # (N, nq) float64, MuJoCo's order; only the restarted rows matter
    qvel: torch.Tensor  # (N, nv)
    episode: EpisodeState  # every row: restarted ones fresh, the others unchanged


@dataclass
class Commanded:
    """One step's actions turned into PD targets."""

    targets: torch.Tensor  # (N, J)
    episode: EpisodeState  # with the clipped actions and the new action queue


@dataclass
class Rewards:
    total: torch.Tensor  # (N,)
    terms: dict[str, torch.Tensor]  # weighted, per env
    errors: dict[str, torch.Tensor]  # tracking term → (N, G) errors


@dataclass
class Observed:
    observations: dict[str, torch.Tensor]  # "teacher", "student"
    history: torch.Tensor  # the new proprioceptive history


def context(spec: StepSpec, raw: tuple[torch.Tensor, ...], episode: EpisodeState
            ) -> StepContext:
    """The robot and its reference at the episode's current frame."""
    motion, frame = episode.motion, episode.frame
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
        actions=episode.actions, last_actions=episode.last_actions,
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
        feedforward = spec.bank.feedforward
        assert feedforward is not None  # the bank computes it for this mode
        return spec.bank.joint_pos[i] + feedforward[i]
    return spec.bank.joint_pos[i]


def joint_targets(spec: StepSpec, actions: torch.Tensor, episode: EpisodeState,
                  delay: torch.Tensor, joint_offset: torch.Tensor) -> Commanded:
    """Actions → PD targets through the per-env action delay and calibration offset; the
    clipped actions become the episode's last ones."""
    clip = spec.cfg.command.action_clip
    actions = actions.float().clamp(-clip, clip)
    queue = torch.cat([actions[None], episode.action_queue[:-1]])
    rows = torch.arange(actions.shape[0], device=actions.device)
    applied = queue[delay, rows] if spec.delayed else actions
    base = action_base(spec, episode.motion, episode.frame)
    if spec.randomized:
        base = base + joint_offset
    return Commanded(
        targets=base + spec.action_scale * applied,
        episode=replace(episode, actions=actions, last_actions=episode.actions,
                        action_queue=queue))


def assist_wrench(spec: StepSpec, raw: tuple[torch.Tensor, ...], episode: EpisodeState,
                  scale: torch.Tensor) -> torch.Tensor:
    """(N, 6) world force and torque on the pelvis pulling it towards the reference root
    of the frame this step moves to, times ``scale`` (the assist curriculum)."""
    cfg = spec.cfg.assist
    assert cfg is not None
    state = spec.state_from(raw)
    i = spec.bank.flat_index(episode.motion, episode.frame + 1)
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
            sigma: dict[str, torch.Tensor], motion: torch.Tensor) -> Rewards:
    """The preset's weighted terms, their sum and each tracking term's (N, G) errors."""
    n = motion.shape[0]
    prior_mask = ctx.is_synthetic.float() if spec.cfg.balance_scope == "synthetic" \
        else torch.ones(n, device=motion.device)
    extra: dict[str, Any] = {"soft_limits": spec.soft_limits, "terminated": terminated,
             "contact_threshold": spec.cfg.observations.contact_threshold_n}
    total = torch.zeros(n, device=motion.device)
    terms, errors = {}, {}
    for term in spec.terms:
        fn = REWARD_TERMS[term.name].fn
        if term.sigma is not None:
            err = fn(ctx, spec.groups)
            value = (spec.shares[term.name] * torch.exp(-err / sigma[term.name][motion])).sum(-1)
            errors[term.name] = err
        else:
            value = fn(ctx, extra)
        if term.prior:
            value = value * prior_mask
        weighted = term.weight * spec.step_dt * value
        terms[term.name] = weighted
        total = total + weighted
    return Rewards(total=total, terms=terms, errors=errors)


def observations(spec: StepSpec, ctx: StepContext, episode: EpisodeState,
                 fresh: torch.Tensor, randomization: torch.Tensor) -> Observed:
    """Teacher and student observations and the new history: rolled by one step, or, where
    ``fresh`` (a new episode), the first proprioception repeated."""
    motion, frame, history = episode.motion, episode.frame, episode.history
    prop = obs.proprioception(ctx, spec.default_joint_pos)
    rolled = torch.cat([history[:, 1:], prop[:, None]], dim=1)
    history = torch.where(fresh[:, None, None], prop[:, None].expand_as(rolled), rolled)
    future_frame = frame[:, None] + spec.future_steps
    i = spec.bank.flat_index(motion[:, None].expand_as(future_frame), future_frame)
    teacher = obs.teacher(
        ctx, spec.default_joint_pos, spec.bank.joint_pos[i],
        spec.bank.body_pos_w[i, spec.anchor], spec.bank.body_rot_w[i, spec.anchor],
        randomization, spec.weight_n)
    parts = [history.reshape(history.shape[0], -1), obs.reference_relative(ctx)]
    if len(spec.student_future_steps):
        ahead = frame[:, None] + spec.student_future_steps
        j = spec.bank.flat_index(motion[:, None].expand_as(ahead), ahead)
        parts.append(obs.student_future(ctx, spec.bank.joint_pos[j],
                                        spec.bank.body_pos_w[j, spec.anchor],
                                        spec.bank.body_rot_w[j, spec.anchor]))
    if spec.cfg.observations.student_base_state:
        parts.append(obs.base_state(ctx))
    student = torch.cat(parts, dim=-1)
    return Observed(observations={"teacher": teacher, "student": student}, history=history)


def evaluate(spec: StepSpec, raw: tuple[torch.Tensor, ...], episode: EpisodeState,
             adaptive: AdaptiveState, proposal: torch.Tensor, draws: torch.Tensor,
             keep_context: bool = False, score: bool = True) -> Evaluation:
    """One step after the physics, ``episode`` being the state it started from: context,
    terminations, timeouts, rewards, the finished episodes' statistics, and the restart of
    the finished environments (reference state initialisation on motion ``proposal`` at a
    frame drawn by the adaptive start bins, from ``draws`` (N, 4 + J) uniform in [0, 1)).
    Every row is computed at fixed shapes; the caller resets the done rows in the
    simulator. Observations come after that (`observe`): with ~1 s episodes most steps
    reset some environment, and observing before the resets would be done twice. Without
    ``score`` (evaluation, which judges by the failure rule alone) the rewards are skipped:
    they are a fifth of an evaluation step's time."""
    frame, episode_step = episode.frame + 1, episode.episode_step + 1
    motion = episode.motion
    ctx = context(spec, raw, replace(episode, frame=frame))
    rules = terminations(ctx, spec.cfg.terminations, list(spec.end_effectors),
                         spec.joint_limits, adaptive.termination_scale)
    terminated = torch.stack(list(rules.values())).any(0)
    time_out = (frame >= spec.bank.lengths[motion] - 1) | (episode_step >= spec.max_episode_steps)
    dones = terminated | time_out
    scored = rewards(spec, ctx, terminated, adaptive.sigma, motion) if score else \
        Rewards(total=torch.zeros_like(time_out, dtype=torch.float32), terms={}, errors={})
    advanced = replace(episode, frame=frame, episode_step=episode_step,
                       error_sum=episode.error_sum + ctx.body_deviation,
                       error_max=torch.maximum(episode.error_max, ctx.body_deviation))
    finished = torch.stack([motion.float(), terminated.float(), advanced.error_sum,
                            advanced.error_max, episode_step.float(), frame.float(),
                            fired_bits(rules)], dim=1)
    start, at_rest = start_frame(spec, proposal, draws[:, 0], draws[:, 1], adaptive)
    restarted = restart(spec, dones, proposal, start, draws[:, 2:], advanced, at_rest)
    return Evaluation(
        context=ctx if keep_context else None, rewards=scored.total, terms=scored.terms,
        errors=scored.errors, rules=rules, terminated=terminated,
        time_out=time_out & ~terminated, dones=dones,
        term_means=torch.stack([value.mean() for value in scored.terms.values()])
        if scored.terms else scored.total.new_zeros(0),
        errors_packed=torch.cat([*scored.errors.values(),
                                 scored.total.new_zeros(scored.total.shape[0], 0)], dim=1),
        finished=finished, restart=restarted)


def observe(spec: StepSpec, raw: tuple[torch.Tensor, ...], episode: EpisodeState,
            fresh: torch.Tensor, randomization: torch.Tensor) -> Observed:
    """Observations of the current state and the new history (``fresh`` marks the
    environments that have just been reset)."""
    return observations(spec, context(spec, raw, episode), episode, fresh, randomization)


def start_frame(spec: StepSpec, motion: torch.Tensor, uniform_bin: torch.Tensor,
                uniform_frame: torch.Tensor, adaptive: AdaptiveState
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Each row's start frame and whether it starts at rest: a ``rest_start_share`` of
    the bin draws below the share start at frame 0 at rest, the rest (rescaled to [0, 1),
    so a share of 0 leaves every draw as it was) pick a frame by the adaptive start bins."""
    share = spec.cfg.command.rest_start_share
    at_rest = uniform_bin < share
    frame = spec.bank.start_frame(motion, ((uniform_bin - share) / (1.0 - share)).clamp(min=0),
                                  uniform_frame, adaptive.start_probs,
                                  adaptive.start_bin_frames)
    return torch.where(at_rest, torch.zeros_like(frame), frame), at_rest


def restart(spec: StepSpec, fresh: torch.Tensor, new_motion: torch.Tensor,
            new_frame: torch.Tensor, uniform: torch.Tensor, episode: EpisodeState,
            at_rest: torch.Tensor) -> Restart:
    """Reference state initialisation of the ``fresh`` environments: the reference's root
    and joints at (new_motion, new_frame), moving as the reference does or, on the
    ``at_rest`` rows, still, with noise from ``uniform`` draws in [0, 1)
    mapped to [-1, 1] and scaled by the config on root xy (columns 0-1) and joints (the
    rest), and their episode buffers cleared (step counter, actions, queue, error
    statistics; the history is `observe`'s, which sees the fresh rows)."""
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
    qvel = torch.cat([bank.root_lin_vel_w[i], ang_local, bank.joint_vel[i]], dim=1)
    qvel = (qvel * (~at_rest).float()[:, None]).double()
    keep = (~fresh).float()
    return Restart(qpos=qpos, qvel=qvel, episode=replace(
        episode, motion=torch.where(fresh, new_motion, episode.motion),
        frame=torch.where(fresh, new_frame, episode.frame),
        episode_step=torch.where(fresh, torch.zeros_like(episode.episode_step),
                                 episode.episode_step),
        actions=episode.actions * keep[:, None],
        last_actions=episode.last_actions * keep[:, None],
        action_queue=episode.action_queue * keep[None, :, None],
        error_sum=episode.error_sum * keep, error_max=episode.error_max * keep))
