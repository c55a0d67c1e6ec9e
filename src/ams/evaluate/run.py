"""`ams eval`: a trained policy on a library, per split and per motion."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ams.atomic import atomic_write, write_text_atomic
from ams.errors import AmsError
from ams.evaluate.metrics import by_split, evaluate_rollout
from ams.evaluate.plots import error_histogram
from ams.evaluate.policy import Policy
from ams.evaluate.rollout import run_rollouts
from ams.learn.config import config_from_run
from ams.learn.rundir import RunDir
from ams.motion.library import Library
from ams.robot import load_robot
from ams.robot.model import latency_substeps
from ams.task.config import Runtime, check_choice

EVAL_STARTS = ("exact", "rest")
# The joints' stops a policy is judged on: those it trained on, the MJCF's soft ones or the
# stiff ones (task.stiff_joint_limits), so runs trained on either compare on both.
EVAL_LIMITS = ("trained", "soft", "stiff")
PER_MOTION_FIELDS = ("name", "source", "split", "success", "frames", "g_mpjpe_mm", "mpjpe_mm",
                     "contact_mismatch_pct", "slippage_m_s", "failure_cause",
                     "joint_overrun_rad")


def evaluate_policy(policy_run: Path, motions: Path, out: Path, split: str | None = None,
                    randomize: bool = False, save_rollouts: bool = False, seed: int = 0,
                    checkpoint: str = "latest", runtime: Runtime | None = None,
                    latency_ms: float = 0.0, start: str = "exact", limits: str = "trained"
                    ) -> dict:
    """``checkpoint``: the run's ``latest`` state, its ``best`` frame-0 evaluation or an
    iteration number; ``latency_ms``: every rollout's command latency (ams play's);
    ``start``: each clip from its first state (``exact``, the paper's rule) or from its
    first pose at rest (``rest``, as a deployed policy starts); ``limits``: the joints'
    stops of its training scene or the soft or stiff ones (EVAL_LIMITS)."""
    check_choice("--start", start, EVAL_STARTS)
    check_choice("--limits", limits, EVAL_LIMITS)
    rundir = RunDir(policy_run)
    meta = rundir.read_config()
    rundir.checkpoint_path(checkpoint)  # a missing one is an error before anything is written
    library = Library.open(motions)
    names = sorted(n for n, e in library.entries.items() if split is None or e.split == split)
    if not names:
        raise AmsError(f"{motions}: no clips in split {split!r}")
    clips = [library.load(n) for n in names]
    splits = [library.entries[n].split for n in names]
    task = config_from_run(meta, policy_run).task
    if limits != "trained":
        task = dataclasses.replace(task, stiff_joint_limits=limits == "stiff")
    timestep = load_robot(task.robot).model.opt.timestep
    latency = latency_substeps(latency_ms, timestep, task.decimation)
    loaded: list[Policy] = []

    def make_policy(obs: dict, num_actions: int) -> Policy:
        loaded.append(Policy(policy_run, obs, num_actions, checkpoint))
        return loaded[-1]

    rollouts = run_rollouts(task, clips, splits, make_policy, randomize, seed=seed,
                            runtime=runtime, latency_substeps=latency,
                            at_rest=start == "rest")
    results = [evaluate_rollout(r) for r in rollouts]
    summary = {
        "policy": str(policy_run.resolve()), "kind": meta["kind"],
        "preset": meta["train"]["preset"], "motions": str(motions.resolve()),
        "split": split or "all", "randomize": randomize, "seed": seed,
        "latency_ms": latency_ms, "start": start,
        "stiff_joint_limits": task.stiff_joint_limits,
        "checkpoint": checkpoint, "iteration": loaded[0].iteration,
        "failed_rollouts": "errors counted up to and including the failure frame",
        "groups": by_split(results),
    }
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "metrics.json", json.dumps(summary, indent=1) + "\n")
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=PER_MOTION_FIELDS)
    writer.writeheader()
    for r in results:
        row = dataclasses.asdict(r)
        writer.writerow({k: row[k] for k in PER_MOTION_FIELDS})
    write_text_atomic(out / "per_motion.csv", buffer.getvalue())
    if save_rollouts:
        for rollout in rollouts:
            arrays: dict[str, Any] = {
                "body_pos": rollout.body_pos, "ref_body_pos": rollout.ref_body_pos,
                "contacts": rollout.contacts, "ref_contacts": rollout.ref_contacts,
                "foot_vel": rollout.foot_vel, "source": rollout.source, "split": rollout.split,
                "fps": rollout.fps}
            if rollout.qpos is not None:
                arrays["qpos"] = rollout.qpos
            if rollout.joint_overrun is not None:
                arrays["joint_overrun"] = rollout.joint_overrun
            with atomic_write(out / "rollouts" / f"{rollout.name}.npz") as handle:
                np.savez_compressed(handle, **arrays)
    error_histogram(results, out / "per_motion_errors.png")
    return summary
