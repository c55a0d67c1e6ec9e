"""Deterministic evaluation rollouts: every motion from its first to its last frame.

Training terminations are off (only the paper's failure rule judges a rollout, afterwards),
reset noise is off, and randomisation only with ``randomize``. Motions run in parallel,
one environment each, in batches. ``ams eval`` plays every clip to its end, so the frames
after a failure are there to look at; the training loop's evaluation stops a batch once
each clip has ended or failed long enough ago for the failure's cause to be judged, which
changes none of the metrics (tests/test_metrics.py) and, while clips still fail, saves most
of the evaluation's time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch

from ams.evaluate.metrics import FALL_WINDOW_S, Rollout, body_errors, joint_overrun
from ams.motion.clip import Clip
from ams.robot import load_robot
from ams.task.config import FAILURE_DEVIATION_M, Runtime, TaskConfig, TerminationConfig
from ams.task.env import TrackingEnv


def evaluation_task(task: TaskConfig, randomize: bool, latency_substeps: int = 0
                    ) -> TaskConfig:
    """The task a policy is judged on: no start noise, no terminations, and one fixed
    command latency (none by default, whatever range it was trained with)."""
    cfg = dataclasses.replace(
        task,
        command=dataclasses.replace(task.command, init_joint_noise=0.0, init_root_noise=0.0,
                                    max_episode_s=1e9,
                                    latency_substeps=(latency_substeps, latency_substeps)),
        terminations=TerminationConfig.off(),
        randomization=dataclasses.replace(task.randomization, enabled=randomize),
        assist=None,  # a training aid only
    )
    return cfg


def run_rollouts(task: TaskConfig, clips: list[Clip], splits: list[str],
                 make_policy: Callable[[dict, int], Callable], randomize: bool = False,
                 batch: int = 32, seed: int = 0, runtime: Runtime | None = None,
                 stop_after_failure: bool = False, latency_substeps: int = 0,
                 at_rest: bool = False) -> list[Rollout]:
    """One rollout per clip; ``make_policy(example_obs, num_actions)`` builds the policy.
    ``stop_after_failure``: a rollout's arrays may end FALL_WINDOW_S after its failure
    frame instead of at the clip's end (module docstring); ``Rollout.clip_frames`` keeps
    the clip's length. ``at_rest``: each clip starts from its first pose standing still
    (where a deployed policy takes over), not moving as the clip does."""
    robot = load_robot(task.robot)
    cfg = evaluation_task(task, randomize, latency_substeps)
    rollouts: list[Rollout] = []
    policy = None
    for start in range(0, len(clips), batch):
        group = clips[start:start + batch]
        env = TrackingEnv(cfg, robot, group, len(group), seed=seed, runtime=runtime)
        env.keep_context, env.score = True, False
        ids = torch.arange(len(group))
        obs = env.reset_to(ids, ids, torch.zeros_like(ids), at_rest=at_rest)
        policy = policy or make_policy(obs, env.num_actions)
        lengths = env.bank.lengths.cpu()
        clip_frames = (lengths - 1).numpy()  # steps 1..T-1 are compared with frames 1..T-1
        # The frames each rollout needs: all of them until it fails, then the failure
        # frame and the window its cause is judged on (metrics._failure_cause).
        needed, failed = clip_frames.copy(), np.zeros(len(group), dtype=bool)
        linger = np.array([max(1, round(FALL_WINDOW_S * c.fps)) for c in group])
        records: dict[str, list] = {k: [] for k in ("pos", "ref", "c", "rc", "v", "q")}
        for step in range(int(clip_frames.max())):
            if stop_after_failure and step >= needed.max():
                break
            obs, _, _, info = env.step(policy(obs))
            if bool(torch.stack(list(info.terminations.values())).any()):
                # A reset mid-rollout would be scored as the reference it restarts from.
                raise RuntimeError("a termination rule fired in an evaluation rollout: "
                                   "TerminationConfig.off() must turn every rule off")
            ctx = info.context
            pos, ref = ctx.body_pos.cpu().numpy().copy(), ctx.ref.body_pos_w.cpu().numpy().copy()
            deviation = body_errors(pos, ref).mean(axis=1)  # as evaluate_rollout judges it
            first = (deviation > FAILURE_DEVIATION_M) & ~failed & (step < clip_frames)
            needed[first] = np.minimum(step + linger[first] + 1, clip_frames[first])
            failed |= first
            records["pos"].append(pos)
            records["ref"].append(ref)
            records["c"].append(ctx.foot_contact.cpu().numpy().copy())
            records["rc"].append(ctx.ref.contacts.cpu().numpy().copy())
            records["v"].append(ctx.foot_vel.cpu().numpy().copy())
            records["q"].append(info.qpos)
        env.close()
        stacked = {k: np.stack(v, axis=1) for k, v in records.items()}  # (N, T, ...)
        overrun = joint_overrun(stacked["q"][..., robot.qpos_adr], robot.joint_limits)
        for i, clip in enumerate(group):
            frames = min(int(clip_frames[i]), len(records["pos"]))
            rollouts.append(Rollout(
                name=clip.name, source=clip.source, split=splits[start + i],
                body_pos=stacked["pos"][i, :frames], ref_body_pos=stacked["ref"][i, :frames],
                contacts=stacked["c"][i, :frames], ref_contacts=stacked["rc"][i, :frames],
                foot_vel=stacked["v"][i, :frames], qpos=stacked["q"][i, :frames],
                fps=clip.fps, clip_frames=int(clip_frames[i]),
                joint_overrun=overrun[i, :frames]))
    return rollouts
