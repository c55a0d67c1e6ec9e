"""Shared fixtures: the real G1 models and the real registry clips (fetched by `make setup`)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ams.assets import sample_clips
from ams.motion.clip import Clip, clip_from_joints
from ams.motion.importers import import_file
from ams.robot import Robot, load_robot


@pytest.fixture(scope="session")
def g1_23() -> Robot:
    return load_robot("g1_23dof")


@pytest.fixture(scope="session")
def g1_29() -> Robot:
    return load_robot("g1_29dof")


@pytest.fixture(scope="session")
def holosoma_paths() -> list[Path]:
    return sample_clips()


@pytest.fixture(scope="session")
def flat_ground_paths(holosoma_paths: list[Path]) -> list[Path]:
    """The holosoma clips made on flat ground (the crawl is on a slope: below z = 0)."""
    return [p for p in holosoma_paths if "slope" not in p.stem]


@pytest.fixture(scope="session")
def real_clip_29(g1_29: Robot, holosoma_paths: list[Path]) -> Clip:
    """A real 29-DoF G1 motion (human box-carrying) from the holosoma wheel."""
    path = next(p for p in holosoma_paths if p.stem == "sub3_largebox_003_mj")
    return import_file(path, g1_29)[0]


def standing_clip(robot: Robot, frames: int = 20, fps: float = 50.0, name: str = "stand",
                  lift: np.ndarray | None = None) -> Clip:
    """The default pose, optionally with the root lifted by ``lift`` (T,) metres."""
    root = np.tile(robot.default_root_pos, (frames, 1))
    if lift is not None:
        root[:, 2] += lift
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    joints = np.tile(robot.default_joint_pos, (frames, 1))
    return clip_from_joints(robot, name=name, fps=fps, root_pos=root, root_quat=quat,
                            joint_pos=joints)


def run_ams(*args: str) -> subprocess.CompletedProcess:
    """The real `ams` command in a subprocess, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "ams.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def swapped_joint_policy(source: Path, target: Path) -> Path:
    """A copy of an exported policy whose metadata lists its first two joints swapped."""
    import onnx

    proto = onnx.load(str(source))
    for entry in proto.metadata_props:
        if entry.key == "joint_names":
            names = entry.value.split(",")
            names[0], names[1] = names[1], names[0]
            entry.value = ",".join(names)
    onnx.save(proto, str(target))
    return target


def lopsided_clip(robot: Robot, frames: int = 40):
    """A clip that is nowhere symmetric: off-centre, turned, one leg and one arm moving."""
    t = np.linspace(0.0, 1.0, frames)[:, None]
    joints = np.tile(robot.default_joint_pos, (frames, 1))
    col = {n: i for i, n in enumerate(robot.joint_names)}
    joints[:, col["left_hip_roll_joint"]] += 0.15 * t[:, 0]
    joints[:, col["left_knee_joint"]] += 0.3 * t[:, 0]
    joints[:, col["waist_yaw_joint"]] += 0.2 * t[:, 0]
    joints[:, col["right_shoulder_roll_joint"]] -= 0.5 * t[:, 0]
    joints[:, col["right_elbow_joint"]] += 0.4 * t[:, 0]
    yaw = 0.4 + 0.3 * t[:, 0]
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    root = np.concatenate([0.1 + 0.2 * t, 0.3 - 0.1 * t, np.full_like(t, 0.76)], axis=1)
    return clip_from_joints(robot, name="lopsided", fps=50.0, root_pos=root, root_quat=quat,
                            joint_pos=joints)


@pytest.fixture(scope="session")
def runs(tmp_path_factory, g1_23):
    """A 2-iteration teacher and student on standing clips, the student exported (the
    deployment tests' policy: residual actions near zero keep the robot standing)."""
    from ams.learn import session
    from ams.motion.library import Library
    from ams.task.motions import standing_reference

    root = tmp_path_factory.mktemp("deploy")
    lib = Library(root / "lib")
    lib.add(standing_reference(g1_23, 1.0))
    balance = standing_reference(g1_23, 0.8)
    balance.name, balance.source, balance.support_foot = "balance", "synthetic", "left"
    lib.add(balance, "test")
    lib.save()
    small = {"num_envs": 4, "max_iterations": 2, "seed": 1}
    session.new_teacher("ams", root / "lib", root / "teacher", compile=False, **small).train()
    session.new_student(root / "teacher", root / "student", **small).train()
    assert run_ams("export", root / "student", "--out", root / "student.onnx").returncode == 0
    zeroed_export(root / "student", root / "student_zero.onnx")
    return root


def zeroed_export(run: Path, out: Path) -> None:
    """A copy of the student ``run`` with its last layer zeroed, exported to ``out``:
    residual actions of exactly 0, so PD replays the reference (a 2-iteration policy is no
    tracker; this one stands for 1 s)."""
    import shutil

    import torch

    copy = run.with_name(run.name + "_zero")
    shutil.copytree(run, copy)
    checkpoint = copy / "checkpoints" / "latest.pt"
    state = torch.load(checkpoint, weights_only=False)
    # Export takes the weight average where the run kept one (learn/policy_average.py).
    weights = [state["algorithm"]["student_state_dict"]]
    if state.get("policy_average"):
        weights.append(state["policy_average"]["policy"])
    for tensors in weights:
        last = max(k for k in tensors if k.startswith("mlp."))
        layer = last.rsplit(".", 1)[0]
        for name in ("weight", "bias"):
            tensors[f"{layer}.{name}"].zero_()
    torch.save(state, checkpoint)
    assert run_ams("export", copy, "--out", out).returncode == 0


@pytest.fixture(scope="session")
def stream_runs(runs):
    """A 2-iteration student of ``runs``' teacher for a streamed reference (no look-ahead:
    task.observations.student_future_steps=[]), exported with its last layer zeroed as
    ``stream_zero.onnx`` (teleoperation's policy)."""
    from ams.learn import session

    root = runs / "stream"
    session.new_student(runs / "teacher", root,
                        settings=["task.observations.student_future_steps=[]"], num_envs=4,
                        max_iterations=2, seed=1).train()
    zeroed_export(root, runs / "stream_zero.onnx")
    return root


@pytest.fixture(scope="session")
def lookahead_runs(runs):
    """A 2-iteration student of ``runs``' teacher that observes the clip's next frames at
    other steps than the default and the base state (task.observations.student_future_steps,
    student_base_state), exported."""
    from ams.learn import session

    root = runs / "lookahead"
    settings = ["task.observations.student_future_steps=[2,5]",
                "task.observations.student_base_state=true"]
    session.new_student(runs / "teacher", root, settings=settings, num_envs=4,
                        max_iterations=2, seed=1).train()
    assert run_ams("export", root, "--out", runs / "lookahead.onnx").returncode == 0
    return root
