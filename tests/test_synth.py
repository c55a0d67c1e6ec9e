"""The synthetic balance generator (Algorithm 1) on the real G1 models, checked by MuJoCo."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.linalg

from ams.motion.library import Library
from ams.motion.validate import check_clip
from ams.robot.dynamics import dynamic_report, foot_poses
from ams.robot.g1 import FOOT_FRICTION
from ams.robot.kinematics import forward_kinematics
from ams.robot.support import support_distance
from ams.synth.config import SynthConfig, layout_config
from ams.synth.generate import Generator, Outcome
from ams.synth.limits import generator_limits
from ams.synth.references import build_references
from ams.synth.sampling import clip_rng, sample_clip
from ams.synth.solver import band_to_dense
from ams.synth.validate import validate_segment

from .conftest import run_ams

CFG = SynthConfig()

pytestmark = pytest.mark.slow  # the generator solves real clips


@pytest.fixture(scope="module")
def generator() -> Generator:
    return Generator("g1_23dof", CFG)


@pytest.fixture(scope="module")
def outcomes(generator: Generator) -> list[Outcome]:
    return [generator.generate(7, i) for i in range(6)]


@pytest.fixture(scope="module")
def accepted(outcomes: list[Outcome]) -> list[Outcome]:
    good = [o for o in outcomes if o.clip is not None]
    assert len(good) >= 3, [o.reason for o in outcomes]
    return good


def _support(outcome: Outcome) -> int:
    assert outcome.clip is not None
    return 0 if outcome.clip.support_foot == "left" else 1


def _com_and_feet(robot, clip):
    """CoM (T, 3) and foot body poses of a clip, by MuJoCo."""
    kin = forward_kinematics(robot, clip.root_pos, clip.root_quat, clip.joint_pos)
    feet_pos, feet_mat = foot_poses(robot, kin)
    return kin.com, feet_pos, feet_mat


def test_com_inside_the_soles_by_mujoco(generator: Generator,
                                       accepted: list[Outcome]) -> None:
    robot = generator.robot
    for outcome in accepted:
        clip = outcome.clip
        assert clip is not None
        com, feet_pos, feet_mat = _com_and_feet(robot, clip)
        data_com = np.array([_mujoco_com(robot, clip, t) for t in (0, clip.frames // 2)])
        np.testing.assert_allclose(com[[0, clip.frames // 2]], data_com, atol=1e-9)
        d = support_distance(robot, com[:, :2], feet_pos, feet_mat, clip.contacts)
        assert (~clip.contacts).any() and clip.contacts.all(1).any()
        assert d.max() <= CFG.epsilon + 1e-6, clip.name


def test_com_is_over_the_support_sole_before_lift_off(generator: Generator,
                                                      accepted: list[Outcome]) -> None:
    """Weight shifts first, then the foot lifts: no CoM jump at lift-off."""
    robot = generator.robot
    for outcome in accepted:
        clip = outcome.clip
        assert clip is not None
        sup = _support(outcome)
        com, feet_pos, feet_mat = _com_and_feet(robot, clip)
        only_support = np.zeros_like(clip.contacts)
        only_support[:, sup] = True
        lift_off = CFG.shift_frames
        before = slice(lift_off - 5, lift_off)
        d = support_distance(robot, com[before, :2], feet_pos[before], feet_mat[before],
                             only_support[before])
        assert d.max() <= CFG.epsilon, clip.name
        step = np.linalg.norm(np.diff(com[lift_off - 3:lift_off + 3, :2], axis=0), axis=1)
        assert step.max() < 0.003, clip.name  # < 15 cm/s at 50 fps


def test_generated_clips_pass_their_own_dynamic_check(generator: Generator,
                                                      accepted: list[Outcome]) -> None:
    robot = generator.robot
    for outcome in accepted:
        clip = outcome.clip
        assert clip is not None
        report = dynamic_report(robot, clip.root_pos, clip.root_quat, clip.joint_pos,
                                clip.contacts, clip.fps)
        assert np.nanmax(report.excursion_m) <= CFG.cop_tolerance_m, clip.name
        assert not report.airborne.any()
        assert np.nanmax(report.friction_ratio) <= FOOT_FRICTION
        assert outcome.numbers["cop_excursion_m"] == pytest.approx(
            np.nanmax(report.excursion_m), abs=1e-4)


def _mujoco_com(robot, clip, t: int) -> np.ndarray:
    import mujoco

    data = mujoco.MjData(robot.model)
    data.qpos[0:3], data.qpos[3:7] = clip.root_pos[t], clip.root_quat[t]
    data.qpos[robot.qpos_adr] = clip.joint_pos[t]
    mujoco.mj_forward(robot.model, data)
    return data.subtree_com[1].copy()


def test_support_foot_fixed_and_flat(generator: Generator, accepted: list[Outcome]) -> None:
    robot = generator.robot
    for outcome in accepted:
        clip = outcome.clip
        assert clip is not None
        sup = _support(outcome)
        kin = forward_kinematics(robot, clip.root_pos, clip.root_quat, clip.joint_pos)
        drift = np.linalg.norm(kin.foot_pos[:, sup] - kin.foot_pos[0, sup], axis=-1)
        assert drift.max() < 0.005, clip.name
        foot = clip.body_quat_w[:, robot.body_index(robot.foot_bodies[sup])]
        tilt = 2 * np.arccos(np.clip(np.abs(np.sum(foot * foot[0], axis=-1)), 0, 1))
        assert tilt.max() < 0.01, clip.name


def test_swing_foot_reaches_feasible_target(generator: Generator) -> None:
    sample = sample_clip(generator.robot, CFG, clip_rng(0, 0))
    sup_site = 0 if sample.support == "left" else 1
    side = 1.0 if sample.support == "right" else -1.0
    start = forward_kinematics(generator.robot, sample.qpos_init[None, 0:3],
                               sample.qpos_init[None, 3:7],
                               sample.qpos_init[None, generator.robot.qpos_adr]).foot_pos[0]
    target = start[sup_site] + np.array([0.15, side * 0.25, 0.0])
    target[2] = 0.25
    sample = dataclasses.replace(sample, swing_target_pos=target, pelvis_height=0.7)
    outcome = generator.generate(0, 0, sample=sample)
    assert outcome.clip is not None, outcome.reason
    clip = outcome.clip
    kin = forward_kinematics(generator.robot, clip.root_pos, clip.root_quat, clip.joint_pos)
    error = np.linalg.norm(kin.foot_pos[CFG.frames - 1, 1 - sup_site] - target)
    assert error < 0.02


def test_infeasible_target_rejected_with_reason(generator: Generator) -> None:
    sample = sample_clip(generator.robot, CFG, clip_rng(0, 1))
    far = sample.swing_target_pos + np.array([1.5, 0.0, 0.0])
    outcome = generator.generate(0, 1, sample=dataclasses.replace(sample, swing_target_pos=far))
    assert outcome.clip is None
    assert outcome.reason == "swing target missed"
    assert outcome.numbers["swing_error_m"] > CFG.target_tolerance_m


def test_joint_limits_and_library_format(generator: Generator,
                                         accepted: list[Outcome]) -> None:
    """Clips stay inside the soft joint ranges, where the tracking task's joint-limit
    penalty is zero: a tracked reference is never penalised for being tracked; the ankle
    pitches keep the wider margin the generator gives them from their stops."""
    from ams.task.config import task_preset
    from ams.task.env import TrackingEnv

    robot = generator.robot
    low, high = generator_limits(robot, CFG).T
    soft_low, soft_high = robot.soft_joint_limits.T
    assert np.all(soft_low > robot.joint_limits[:, 0])
    assert np.all(low >= soft_low) and np.all(high <= soft_high)
    ankle = np.array(["ankle_pitch" in name for name in robot.joint_names])
    assert ankle.sum() == 2
    assert np.all(low[ankle] > soft_low[ankle] + 0.05) and np.all(high[ankle] < soft_high[ankle])
    env = TrackingEnv(task_preset("ams"), generator.robot, [accepted[0].clip], 1)
    np.testing.assert_allclose(env.spec.soft_limits.numpy(), generator.robot.soft_joint_limits,
                               atol=1e-6)  # the penalty's range is this range
    env.close()
    for outcome in accepted:
        clip = outcome.clip
        assert clip is not None
        assert np.all(clip.joint_pos >= low - 1e-9) and np.all(clip.joint_pos <= high + 1e-9)
        assert check_clip(clip) == []
        assert clip.source == "synthetic" and clip.fps == CFG.fps
        assert clip.frames == 2 * CFG.frames + CFG.hold_frames


def test_layout_and_contact_labels(accepted: list[Outcome]) -> None:
    for outcome in accepted:
        clip = outcome.clip
        assert clip is not None
        sup = _support(outcome)
        n, shift, hold = CFG.frames, CFG.shift_frames, CFG.hold_frames
        assert clip.contacts[:, sup].all()
        swing = clip.contacts[:, 1 - sup]
        assert swing[:shift].all() and not swing[shift:n + hold + n - shift].any()
        assert swing[-shift:].all()
        np.testing.assert_allclose(clip.joint_pos[n:n + hold], np.repeat(
            clip.joint_pos[n - 1:n], hold, axis=0))
        np.testing.assert_allclose(clip.joint_pos[n + hold:], clip.joint_pos[:n][::-1])


def test_validation_rejects_floor_penetration(generator: Generator,
                                              outcomes: list[Outcome]) -> None:
    sample = next(o.sample for o in outcomes if o.clip is not None)
    assert sample is not None
    q, refs, violation = generator.solve(sample)
    assert validate_segment(generator.robot, CFG, sample, refs, q, violation)[0] is None
    sunk = q.copy()
    sunk[:, 2] -= 0.03
    reason, numbers = validate_segment(generator.robot, CFG, sample, refs, sunk, violation)
    assert reason in ("support foot drift", "floor penetration")
    refs.support_pos[:, 2] -= 0.03  # the same sunk pose, asked for: only the floor is wrong
    asked = dataclasses.replace(sample, swing_target_pos=sample.swing_target_pos - [0, 0, 0.03])
    reason, numbers = validate_segment(generator.robot, CFG, asked, refs, sunk, violation)
    assert reason == "floor penetration" and numbers["floor_penetration_m"] > 0.02


def test_configurable_layout() -> None:
    cfg = layout_config(fps=30.0, segment_s=3.0, hold_s=0.5, reverse=False)
    outcome = Generator("g1_23dof", cfg).generate(7, 0)
    assert outcome.clip is not None, outcome.reason
    assert outcome.clip.frames == 90 + 15 and outcome.clip.fps == 30.0
    assert check_clip(outcome.clip) == []


def test_a_segment_too_fast_for_the_floor_is_rejected_by_dynamics() -> None:
    """One second to shift the weight and lift a leg: the CoM can be kept over the soles,
    but the centre of pressure it needs cannot."""
    cfg = layout_config(segment_s=1.0)
    reasons = {Generator("g1_23dof", cfg).generate(7, i).reason for i in range(2)}
    assert reasons & {"centre of pressure", "friction", "airborne"}, reasons


def test_same_seed_same_clips(generator: Generator, outcomes: list[Outcome]) -> None:
    fresh = Generator("g1_23dof", CFG)
    for index in (0, 3):
        again = fresh.generate(7, index)
        first = outcomes[index]
        assert again.reason == first.reason
        if first.clip is not None:
            assert again.clip is not None
            assert again.clip.to_npz_bytes() == first.clip.to_npz_bytes()
    other = fresh.generate(8, 0)
    assert other.sample is not None and outcomes[0].sample is not None
    assert not np.allclose(other.sample.swing_target_pos, outcomes[0].sample.swing_target_pos)


def test_banded_step_equals_dense(generator: Generator) -> None:
    sample = sample_clip(generator.robot, CFG, clip_rng(1, 0))
    refs = build_references(generator.robot, CFG, sample)
    problem, lm = generator.problem, generator.lm
    problem.set_task(sample.support, refs, sample.qpos_init, stage=2)
    q = np.tile(sample.qpos_init, (CFG.frames, 1))
    _, r = lm.cost(q)
    band, grad = lm.normal_equations(q, r)
    band[0] += 1e-3 * (band[0] + 1e-3)
    dense = scipy.linalg.solve(band_to_dense(band), grad, assume_a="pos")
    np.testing.assert_allclose(lm.solve_step(band, grad), -dense, rtol=1e-6, atol=1e-9)


def test_29dof_clip_valid() -> None:
    outcome = Generator("g1_29dof", CFG).generate(0, 2)
    assert outcome.clip is not None, outcome.reason
    assert check_clip(outcome.clip) == []
    assert outcome.clip.joint_pos.shape[1] == 29


def test_cli_writes_valid_resumable_library(tmp_path) -> None:
    parallel, resumed = tmp_path / "parallel", tmp_path / "resumed"
    done = run_ams("synth", "--count", "3", "--seed", "5", "--out", parallel, "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert "accepted" in done.stdout and (parallel / "contact_sheet.png").stat().st_size > 0
    first = run_ams("synth", "--count", "2", "--seed", "5", "--out", resumed, "--sheet", "0")
    assert first.returncode == 0, first.stderr
    before = Library(resumed).entries
    second = run_ams("synth", "--count", "3", "--seed", "5", "--out", resumed, "--sheet", "0")
    assert second.returncode == 0, second.stderr
    after = Library(resumed).entries
    assert len(after) == 3 and all(after[n] == e for n, e in before.items())
    assert {n: e.sha256 for n, e in after.items()} == {
        n: e.sha256 for n, e in Library(parallel).entries.items()}
    again = run_ams("synth", "--count", "3", "--seed", "5", "--out", resumed)
    assert again.returncode == 0 and "already has 3" in " ".join(again.stdout.split())
    check = run_ams("motion", "check", resumed)
    assert check.returncode == 0, check.stdout
    manifest = json.loads((resumed / "manifest.json").read_text())
    assert {c["source"] for c in manifest["clips"]} == {"synthetic"}
    assert {c["support_foot"] for c in manifest["clips"]} <= {"left", "right"}


def test_cli_unknown_robot_is_one_line_error(tmp_path) -> None:
    result = run_ams("synth", "--count", "1", "--robot", "h1", "--out", tmp_path / "x")
    assert result.returncode == 2
    assert result.stderr.strip().startswith("error: unknown robot")
