"""Retargeting benchmark on a real CMU clip: warm-started IK against a cold-start baseline.

Timed in one process on one core: ``frames_per_s`` is the IK alone, ``pipeline_frames_per_s``
the whole clip path (targets, IK, grounding, feasibility filter, clip forward kinematics).
The baseline solves every frame from the default pose (as a retargeter without temporal
warm start must); both runs see the same targets, in one process, so the ratio is fair.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from ams.assets import cmu_bvh
from ams.retarget.ik import COLD_ITERATIONS, FrameIK, FrameTargets
from ams.retarget.pipeline import resample_points, retarget_points
from ams.retarget.sources import read_bvh
from ams.retarget.targets import K, Targets, build_targets
from ams.robot import load_robot
from ams.robot.g1 import DEFAULT_ROBOT


def _ee_error(ik: FrameIK, qpos: np.ndarray, targets: Targets) -> np.ndarray:
    model, data = ik.model, mujoco.MjData(ik.model)
    wrists = [model.site("ams_left_wrist").id, model.site("ams_right_wrist").id]
    sites = [model.site(s).id for s in ik.robot.foot_sites]
    errors = np.empty((len(qpos), 4))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        want = np.concatenate([targets.points[t, [K["left_wrist"], K["right_wrist"]]],
                               targets.foot_pos[t]])
        got = np.concatenate([data.site_xpos[wrists], data.site_xpos[sites]])
        errors[t] = np.linalg.norm(got - want, axis=-1)
    return errors


def _timed(ik: FrameIK, targets: Targets, fps: float) -> tuple[float, np.ndarray]:
    ik.reset()
    start = time.perf_counter()
    qpos = np.stack([ik.solve(FrameTargets.at(targets, t), 1.0 / fps)
                     for t in range(targets.frames)])
    return time.perf_counter() - start, qpos


def bench_retarget(clip: str = "01_01", frames: int = 500, fps: float = 50.0,
                   robot: str = DEFAULT_ROBOT) -> dict:
    """One JSON-ready dict: warm-start frames/s and error, baseline, and their ratio."""
    human = read_bvh(cmu_bvh(clip))
    points = resample_points(human.keypoints(), human.fps, fps)[1:frames + 1]  # skip T-pose
    g1 = load_robot(robot)
    warm, cold = FrameIK(g1), FrameIK(g1, warm_start=False)
    targets = build_targets(points, warm.skeleton, fps)
    _timed(warm, Targets(**{k: v[:5] for k, v in vars(targets).items()}), fps)  # warm-up
    warm_s, warm_q = _timed(warm, targets, fps)
    cold_s, cold_q = _timed(cold, targets, fps)
    warm_err, cold_err = _ee_error(warm, warm_q, targets), _ee_error(cold, cold_q, targets)
    start = time.perf_counter()  # the whole clip path: targets, IK, floor, filter, clip FK
    retarget_points(clip, clip, points, fps, g1, fps, ik=warm)
    pipeline_s = time.perf_counter() - start
    return {
        "bench": "retarget",
        "clip": f"CMU {clip} ({human.fps:.0f} fps → {fps:g} fps)",
        "robot": robot,
        "frames": int(targets.frames),
        "iterations_per_frame": warm.iterations,
        "frames_per_s": round(targets.frames / warm_s, 1),
        "pipeline_frames_per_s": round(targets.frames / pipeline_s, 1),
        "ee_error_mean_m": round(float(warm_err.mean()), 5),
        "ee_error_p95_m": round(float(np.percentile(warm_err, 95)), 5),
        "baseline": "cold-start IK (each frame from the default pose, "
                    f"{COLD_ITERATIONS} iterations)",
        "baseline_frames_per_s": round(targets.frames / cold_s, 1),
        "baseline_ee_error_mean_m": round(float(cold_err.mean()), 5),
        "speedup_vs_baseline": round(cold_s / warm_s, 2),
    }
