"""One support geometry (the physical sole) and the required-CoP check built on it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from ams.motion import quat
from ams.motion.clip import clip_from_joints
from ams.robot.dynamics import dynamic_report, foot_poses, ground_wrench
from ams.robot.kinematics import forward_kinematics, qpos_batch
from ams.robot.support import sole, sole_corners_world, support_distance
from ams.task.config import task_preset
from ams.task.env import TrackingEnv
from ams.task.rewards import com_support

from .conftest import run_ams, standing_clip


def test_sole_spans_the_foot_collision_geoms(g1_23) -> None:
    s = sole(g1_23)
    low_x, high_x = s.centre[0] - s.half_size[0], s.centre[0] + s.half_size[0]
    # The G1's seven foot spheres and their radius, measured from the model.
    assert low_x == pytest.approx(-0.064, abs=2e-3) and high_x == pytest.approx(0.142, abs=2e-3)
    assert s.half_size[1] == pytest.approx(0.036, abs=2e-3)
    model, data = g1_23.model, mujoco.MjData(g1_23.model)
    data.qpos[:] = model.key("default").qpos
    mujoco.mj_kinematics(model, data)
    for side in (0, 1):
        body = model.body(g1_23.foot_bodies[side]).id
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
                 and model.geom_contype[g]]
        lowest = min(data.geom_xpos[g, 2] - model.geom_size[g, 0] for g in geoms)
        # The sole's height in the foot frame is where the spheres touch the floor.
        sole_z = data.xpos[body, 2] + (data.xmat[body].reshape(3, 3) @ s.centre)[2]
        assert sole_z == pytest.approx(lowest, abs=2e-3)


def test_standing_needs_its_weight_under_its_com(g1_23) -> None:
    clip = standing_clip(g1_23, frames=30)
    qpos = qpos_batch(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos)
    wrench = ground_wrench(g1_23, qpos, clip.fps)
    com = forward_kinematics(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos).com
    np.testing.assert_allclose(wrench.force[:, 2], g1_23.mass_kg * 9.81, rtol=1e-6)
    np.testing.assert_allclose(wrench.cop, com[:, :2], atol=1e-6)
    report = dynamic_report(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos,
                            clip.contacts, clip.fps)
    assert np.nanmax(report.excursion_m) == 0.0 and not report.airborne.any()
    assert report.summary()["cop_beyond_2cm"] == 0.0
    assert report.summary()["longest_unsupported_s"] == 0.0


def test_weight_with_no_foot_labelled_down_is_unsupported(g1_23) -> None:
    """A still pose labelled off the floor for 10 of its 30 frames is a 'flight' that needs
    the robot's weight from the ground: those frames, and only those, are unsupported."""
    clip = standing_clip(g1_23, frames=30)
    contacts = clip.contacts.copy()
    contacts[10:20] = False
    report = dynamic_report(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos,
                            contacts, clip.fps)
    assert np.flatnonzero(report.unsupported).tolist() == list(range(10, 20))
    assert not report.airborne.any()
    assert report.summary()["longest_unsupported_s"] == pytest.approx(10 / clip.fps)


def _leaning(robot, angle: float, frames: int = 30):
    """The standing pose tipped forward about the ankles, soles kept flat: a statue whose
    CoM is ahead of its toes."""
    base = standing_clip(robot, frames=2)
    kin = forward_kinematics(robot, base.root_pos, base.root_quat, base.joint_pos)
    ankle = kin.body_pos[0, robot.body_index(robot.foot_bodies[0])]
    tilt = Rotation.from_euler("y", angle)
    root = ankle + tilt.apply(base.root_pos[0] - ankle)
    root_quat = quat.xyzw_to_wxyz((tilt * Rotation.from_quat(
        quat.wxyz_to_xyzw(base.root_quat[0]))).as_quat())
    joints = base.joint_pos[0].copy()
    for side in ("left", "right"):
        joints[robot.joint_names.index(f"{side}_ankle_pitch_joint")] -= angle
    return clip_from_joints(robot, name="lean", fps=50.0, root_pos=np.tile(root, (frames, 1)),
                            root_quat=np.tile(root_quat, (frames, 1)),
                            joint_pos=np.tile(joints, (frames, 1)),
                            contacts=np.ones((frames, 2), dtype=bool))


def test_a_com_beyond_the_toes_is_flagged(g1_23) -> None:
    clip = _leaning(g1_23, 0.35)
    foot = g1_23.body_index(g1_23.foot_bodies[0])
    upright = standing_clip(g1_23, frames=2).body_quat_w[0, foot]
    np.testing.assert_allclose(clip.body_quat_w[:, foot], np.tile(upright, (clip.frames, 1)),
                               atol=1e-6)  # the soles are as flat as when standing
    report = dynamic_report(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos,
                            clip.contacts, clip.fps)
    assert report.share_beyond(0.05) == 1.0
    assert _leaning(g1_23, 0.0).body_pos_w[0, 0, 2] == pytest.approx(
        standing_clip(g1_23, 2).body_pos_w[0, 0, 2])


def _hull_distance_reference(point: np.ndarray, corners: np.ndarray) -> float:
    """SciPy's convex hull, distance to its nearest edge: an independent reference."""
    hull = ConvexHull(corners)
    if np.all(hull.equations[:, :2] @ point + hull.equations[:, 2] <= 1e-12):
        return 0.0
    best = np.inf
    for i, j in hull.simplices:
        a, b = corners[i], corners[j]
        t = np.clip(np.dot(point - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(point - a - t * (b - a))))
    return best


def test_support_distance_is_the_distance_to_the_soles_hull(g1_23) -> None:
    rng = np.random.default_rng(0)
    clip = standing_clip(g1_23, frames=2)
    kin = forward_kinematics(g1_23, clip.root_pos[:1], clip.root_quat[:1], clip.joint_pos[:1])
    feet_pos, feet_mat = foot_poses(g1_23, kin)
    feet_pos[0, 1, :2] += [0.12, -0.05]  # one foot ahead: a hull that is no rectangle
    yaw = Rotation.from_euler("z", 0.4).as_matrix()
    feet_mat[0, 1] = yaw @ feet_mat[0, 1]
    corners = sole_corners_world(g1_23, feet_pos[0], feet_mat[0])  # (2, 4, 2)
    points = feet_pos[0, :, :2].mean(0) + rng.uniform(-0.35, 0.35, (300, 2))
    for support in ([True, False], [False, True], [True, True]):
        mask = np.tile(support, (len(points), 1))
        got = support_distance(g1_23, points, np.repeat(feet_pos, len(points), 0),
                               np.repeat(feet_mat, len(points), 0), mask)
        down = corners[np.flatnonzero(support)].reshape(-1, 2)
        expected = [_hull_distance_reference(p, down) for p in points]
        np.testing.assert_allclose(got, expected, atol=1e-9)
        assert (got == 0).any() and (got > 0.05).any()
    none = support_distance(g1_23, points[:3], np.repeat(feet_pos, 3, 0),
                            np.repeat(feet_mat, 3, 0), np.zeros((3, 2), dtype=bool))
    assert np.isnan(none).all()


def test_the_com_support_reward_measures_the_same_distance(g1_23) -> None:
    """The reward's error is the squared distance the generator and the checks compute."""
    clip = _leaning(g1_23, 0.2, frames=40)
    env = TrackingEnv(task_preset("ams"), g1_23, [clip], num_envs=4, seed=0)
    env.reset_to(torch.arange(4), torch.zeros(4, dtype=torch.long),
                 torch.tensor([0, 5, 10, 15]))
    for _ in range(3):
        env.step(torch.zeros(4, env.num_actions))
        ctx = env.context()
        state = ctx.state
        err = com_support(ctx, env.spec.groups)[:, 0].numpy()
        feet = [g1_23.body_index(b) for b in g1_23.foot_bodies]
        d = support_distance(g1_23, state.com_w[:, :2].numpy(),
                             state.body_pos_w[:, feet].numpy(),
                             state.body_rot_w[:, feet].numpy(), ctx.ref.contacts.numpy())
        np.testing.assert_allclose(err, d ** 2, atol=1e-7)
        assert (d > 0).any()


@pytest.mark.slow
def test_motion_check_dynamic_reports_each_clip(g1_23, tmp_path) -> None:
    standing_clip(g1_23, frames=30).save(tmp_path / "stand.npz")
    _leaning(g1_23, 0.35).save(tmp_path / "lean.npz")
    hopping = standing_clip(g1_23, frames=30, name="hop")
    hopping.contacts[5:25] = False
    hopping.save(tmp_path / "hop.npz")
    for name, cell in (("stand", "0.0%"), ("lean", "100.0%"), ("hop", "0.40")):
        result = run_ams("motion", "check", "--dynamic", tmp_path / f"{name}.npz")
        assert result.returncode == 0, result.stdout + result.stderr
        row = next(line for line in result.stdout.splitlines() if name in line)
        assert cell in row, result.stdout
