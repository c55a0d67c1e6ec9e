"""`ams play`: every clip of a library through an exported policy, with the paper's metrics."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

from ams.atomic import write_text_atomic
from ams.deploy.play import Player, play_clip
from ams.deploy.policy_file import load_policy_file
from ams.errors import AmsError
from ams.evaluate.metrics import by_split, evaluate_rollout
from ams.motion.clip import load_clip
from ams.motion.library import Library
from ams.robot import load_robot
from ams.task.config import check_choice

STARTS = ("exact", "bridge", "dds")


def play_policy(policy_path: Path, motion: Path, out: Path | None = None,
                split: str | None = None, estimator: str = "perfect",
                latency_ms: float = 0.0, start: str = "exact", stiff_limits: bool = False,
                domain: int = 1, band_s: float | None = None,
                progress: Callable[[str], object] | None = None) -> dict:
    """Metrics per clip and over all of them (the layout of ``ams eval``'s groups);
    ``estimator``: a base-state policy's (ams.deploy.play.ESTIMATORS); ``latency_ms``:
    the command latency (Player); ``start``: ``exact``, each clip from its first state,
    or ``bridge``, the bridge's auto start and controller in lockstep
    (ams.bridge.lockstep), where a base-state policy runs on the controller's filter, or
    ``dds``, `ams robot sim` and `ams deploy --auto-start` as two processes on DDS
    ``domain`` (ams.bridge.processes; their records under ``out``/dds, ``band_s`` the
    robot sim's band; ``progress`` hears of each clip as it ends, minutes of real time);
    ``stiff_limits``: the joints' stops as stiff as MuJoCo keeps stable
    (ams.robot.model.stiffen_joint_limits)."""
    check_choice("--start", start, STARTS)
    if start == "dds" and latency_ms:
        raise AmsError("--latency-ms: with --start dds the latency is the two processes' own")
    policy = load_policy_file(policy_path)
    robot = load_robot(policy.robot)
    if motion.is_dir():
        library = Library.open(motion)
        names = [n for n, e in library.entries.items() if split in (None, e.split)]
        clips = [(library.load(n), library.entries[n].split) for n in names]
        files = [library.path(n) for n in names]
    elif motion.suffix == ".npz":
        clips, files = [(load_clip(motion), "train")], [motion]
    else:
        raise AmsError(f"--motion {motion}: a clip (.npz) or a library folder")
    if not clips:
        raise AmsError(f"{motion}: no clips{f' in split {split}' if split else ''}")
    player = Player(policy, robot, estimator, latency_ms, stiff_limits)
    for clip, _ in clips:
        if abs(clip.fps * policy.control_period_s - 1.0) > 1e-6:
            raise AmsError(f"{clip.name}: {clip.fps:g} fps, the policy runs at "
                           f"{1 / policy.control_period_s:g} Hz")
    if start == "bridge":
        from ams.bridge.lockstep import bridge_rollout
        from ams.bridge.robot_sim import RobotSimConfig

        sim_cfg = RobotSimConfig(stiff_limits=stiff_limits)
        metrics = [bridge_rollout(policy, robot, clip, s, latency_ms, sim_cfg=sim_cfg)
                   for clip, s in clips]
        estimator = "controller"
    elif start == "dds":
        import contextlib
        import tempfile

        from ams.bridge.processes import process_rollout

        metrics = []
        # The two processes' files: kept under --out, else in a folder that goes with the run.
        place = (contextlib.nullcontext(str(out / "dds")) if out is not None
                 else tempfile.TemporaryDirectory())
        with place as where:
            workdir = Path(where)
            for (clip, s), path in zip(clips, files, strict=True):
                metrics.append(process_rollout(policy_path, policy, robot, clip, path, s,
                                               workdir, domain, stiff_limits, band_s))
                if progress is not None:
                    m = metrics[-1]
                    progress(f"{clip.name}: {'tracked' if m.success else m.failure_cause} "
                             f"({m.frames} of {clip.frames - 1} frames, g-MPJPE "
                             f"{m.g_mpjpe_mm:.0f} mm)")
        estimator = "controller"
    else:
        metrics = [evaluate_rollout(play_clip(player, clip, s)) for clip, s in clips]
    rows: list[dict] = [{"name": m.name, "split": m.split, "success": m.success,
                         "frames": m.frames, "g_mpjpe_mm": m.g_mpjpe_mm,
                         "mpjpe_mm": m.mpjpe_mm, "failure_cause": m.failure_cause,
                         "joint_overrun_rad": m.joint_overrun_rad}
                        for m in metrics]
    result = {"policy": str(policy_path), "motions": str(motion), "estimator": estimator,
              "latency_ms": latency_ms, "start": start, "stiff_limits": stiff_limits,
              "groups": by_split(metrics), "clips": rows}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "play_metrics.json", json.dumps(result, indent=1) + "\n")
        with open(out / "play_per_clip.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return result
