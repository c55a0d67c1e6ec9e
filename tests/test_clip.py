import hashlib

import numpy as np
import pytest

from ams.errors import ClipError
from ams.motion.clip import clip_from_joints, load_clip
from ams.motion.contacts import foot_contacts

from .conftest import standing_clip


def test_clip_round_trips_through_npz_exactly(g1_23, tmp_path):
    clip = standing_clip(g1_23)
    path = clip.save(tmp_path / "stand.npz")
    loaded = load_clip(path)
    assert loaded.name == "stand" and loaded.robot == "g1_23dof" and loaded.fps == 50.0
    assert loaded.joint_names == g1_23.joint_names and loaded.body_names == g1_23.body_names
    np.testing.assert_allclose(loaded.body_pos_w, clip.body_pos_w, atol=1e-6)
    assert loaded.contacts.dtype == np.bool_
    # Deterministic bytes: the same clip hashes the same, so re-imports are no-ops.
    assert hashlib.sha256(clip.to_npz_bytes()).digest() == hashlib.sha256(
        loaded.to_npz_bytes()).digest()


def test_velocities_come_from_finite_differences(g1_23):
    frames, fps = 30, 50.0
    t = np.arange(frames) / fps
    root = np.tile(g1_23.default_root_pos, (frames, 1))
    root[:, 0] += 0.8 * t  # walking forward at 0.8 m/s
    yaw = 0.5 * t  # turning at 0.5 rad/s
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    joints = np.tile(g1_23.default_joint_pos, (frames, 1))
    knee = g1_23.joint_names.index("left_knee_joint")
    joints[:, knee] += 0.3 * t
    clip = clip_from_joints(g1_23, name="turn", fps=fps, root_pos=root, root_quat=quat,
                            joint_pos=joints)
    np.testing.assert_allclose(clip.body_lin_vel_w[:, 0], np.tile([0.8, 0, 0], (frames, 1)),
                               atol=1e-9)
    np.testing.assert_allclose(clip.body_ang_vel_w[:, 0], np.tile([0, 0, 0.5], (frames, 1)),
                               atol=1e-6)
    # Bodies outside the bending left leg turn with the root only.
    rigid = [i for i, n in enumerate(g1_23.body_names) if not n.startswith("left_") or
             "hip" in n or "shoulder" in n or "elbow" in n or "wrist" in n]
    np.testing.assert_allclose(clip.body_ang_vel_w[:, rigid],
                               np.broadcast_to([0, 0, 0.5], (frames, len(rigid), 3)), atol=1e-6)
    shin = g1_23.body_index("left_knee_link")
    assert np.linalg.norm(clip.body_ang_vel_w[:, shin] - [0, 0, 0.5], axis=1) == pytest.approx(
        np.full(frames, 0.3), abs=1e-3)
    np.testing.assert_allclose(clip.joint_vel[:, knee], 0.3, atol=1e-9)


def test_contact_labels_follow_foot_height_and_speed():
    fps = 50.0
    frames = 50
    feet = np.zeros((frames, 2, 3))
    feet[:, 1, 1] = -0.2
    feet[20:30, 0, 2] = 0.15  # left foot lifted between frames 20 and 29
    feet[:, 1, 0] = np.where(np.arange(frames) >= 40, np.arange(frames) * 0.02, 0.8)  # slides
    contacts = foot_contacts(feet, fps)
    assert contacts[:18, 0].all() and not contacts[20:30, 0].any() and contacts[32:, 0].all()
    assert contacts[:39, 1].all() and not contacts[41:, 1].any()  # 1 m/s slide: not a contact


def test_contacts_of_a_jumping_clip(g1_23):
    lift = np.zeros(40)
    lift[15:25] = 0.25
    clip = standing_clip(g1_23, frames=40, lift=lift)
    assert clip.contacts[:13].all() and not clip.contacts[15:25].any() and clip.contacts[27:].all()


@pytest.mark.parametrize("change, message", [
    (dict(fps=0.0), "fps must be positive"),
    (dict(source="dream"), "source must be one of"),
    (dict(joint_pos=np.zeros((10, 5))), "joint_pos must be"),
    (dict(joint_pos=np.full((10, 23), np.nan)), "NaN"),
])
def test_clip_from_joints_rejects_bad_input(g1_23, change, message):
    args = dict(name="bad", fps=50.0, root_pos=np.zeros((10, 3)),
                root_quat=np.tile([1.0, 0, 0, 0], (10, 1)), joint_pos=np.zeros((10, 23)))
    args.update(change)
    with pytest.raises(ClipError, match=message):
        clip_from_joints(g1_23, **args)
