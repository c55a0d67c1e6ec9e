"""Deterministic evaluation rollouts: every motion from its first to its last frame.

Training terminations are off (only the paper's failure rule judges a rollout, afterwards),
reset noise is off, and randomisation only with ``randomize``. Motions run in parallel,
one environment each, in batches.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch

from ams.evaluate.metrics import Rollout
from ams.motion.clip import Clip
from ams.robot import load_robot
from ams.task.config import Runtime, TaskConfig, TerminationConfig
from ams.task.env import TrackingEnv


def evaluation_task(task: TaskConfig, randomize: bool) -> TaskConfig:
    cfg = dataclasses.replace(
        task,
        command=dataclasses.replace(task.command, init_joint_noise=0.0, init_root_noise=0.0,
                                    max_episode_s=1e9),
        terminations=TerminationConfig.off(),
        randomization=dataclasses.replace(task.randomization, enabled=randomize),
        assist=None,  # a training aid only
    )
    return cfg


def run_rollouts(task: TaskConfig, clips: list[Clip], splits: list[str],
                 make_policy: Callable[[dict, int], Callable], randomize: bool = False,
                 batch: int = 32, seed: int = 0, runtime: Runtime | None = None
                 ) -> list[Rollout]:
    """One rollout per clip; ``make_policy(example_obs, num_actions)`` builds the policy."""
    robot = load_robot(task.robot)
    cfg = evaluation_task(task, randomize)
    rollouts: list[Rollout] = []
    policy = None
    for start in range(0, len(clips), batch):
        group = clips[start:start + batch]
        env = TrackingEnv(cfg, robot, group, len(group), seed=seed, runtime=runtime)
        env.keep_context = True
        ids = torch.arange(len(group))
        obs = env.reset_to(ids, ids, torch.zeros_like(ids))
        policy = policy or make_policy(obs, env.num_actions)
        lengths = env.bank.lengths.cpu()
        records: dict[str, list] = {k: [] for k in ("pos", "ref", "c", "rc", "v", "q")}
        for _ in range(int(lengths.max()) - 1):
            obs, _, _, info = env.step(policy(obs))
            ctx = info.context
            records["pos"].append(ctx.body_pos.cpu().numpy().copy())
            records["ref"].append(ctx.ref.body_pos_w.cpu().numpy().copy())
            records["c"].append(ctx.foot_contact.cpu().numpy().copy())
            records["rc"].append(ctx.ref.contacts.cpu().numpy().copy())
            records["v"].append(ctx.foot_vel.cpu().numpy().copy())
            records["q"].append(info.qpos)
        env.close()
        stacked = {k: np.stack(v, axis=1) for k, v in records.items()}  # (N, T, ...)
        for i, clip in enumerate(group):
            frames = int(lengths[i]) - 1  # steps 1..T-1 are compared with frames 1..T-1
            rollouts.append(Rollout(
                name=clip.name, source=clip.source, split=splits[start + i],
                body_pos=stacked["pos"][i, :frames], ref_body_pos=stacked["ref"][i, :frames],
                contacts=stacked["c"][i, :frames], ref_contacts=stacked["rc"][i, :frames],
                foot_vel=stacked["v"][i, :frames], qpos=stacked["q"][i, :frames],
                fps=clip.fps))
    return rollouts
