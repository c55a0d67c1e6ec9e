import pickle
import warnings

import numpy as np
import pytest

from ams.errors import ClipError
from ams.motion import quat
from ams.motion.importers import import_file
from ams.motion.safe_pickle import load_pickle
from ams.robot import LOCKED_IN_23DOF


def _write_pickle(path, obj):
    with open(path, "wb") as handle:
        pickle.dump(obj, handle)
    return path


def _exports(clip, tmp_path):
    """The real clip written in every supported foreign format."""
    root, rot, joints = clip.root_pos, clip.root_quat, clip.joint_pos
    fps = np.array([int(clip.fps)])
    np.savez(tmp_path / "beyondmimic.npz", fps=fps, joint_pos=joints, joint_vel=clip.joint_vel,
             body_pos_w=clip.body_pos_w, body_quat_w=clip.body_quat_w,
             body_lin_vel_w=clip.body_lin_vel_w, body_ang_vel_w=clip.body_ang_vel_w)
    np.savez(tmp_path / "holosoma.npz", fps=fps, joint_names=np.array(clip.joint_names),
             joint_pos=np.concatenate([root, rot, joints], axis=1),
             body_pos_w=clip.body_pos_w[:, :3] * 0 + 5.0,  # garbage bodies must be ignored
             body_quat_w=clip.body_quat_w[:, :3])
    _write_pickle(tmp_path / "ams_generator.pkl", {"clip0": {
        "root_trans_offset": root, "root_rot": quat.wxyz_to_xyzw(rot), "dof": joints,
        "fps": clip.fps, "stance_leg": 1}})
    _write_pickle(tmp_path / "gmr.pkl", {"root_pos": root, "root_rot": quat.wxyz_to_xyzw(rot),
                                         "dof_pos": joints, "fps": clip.fps})
    clip.save(tmp_path / "ams_clip.npz")
    return ["beyondmimic.npz", "holosoma.npz", "ams_generator.pkl", "gmr.pkl", "ams_clip.npz"]


def test_every_importer_round_trips_a_real_clip(real_clip_29, g1_29, tmp_path):
    for name in _exports(real_clip_29, tmp_path):
        [clip] = import_file(tmp_path / name, g1_29)
        assert clip.frames == real_clip_29.frames, name
        np.testing.assert_allclose(clip.joint_pos, real_clip_29.joint_pos, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(clip.body_pos_w, real_clip_29.body_pos_w, atol=1e-5,
                                   err_msg=name)
    [generated] = import_file(tmp_path / "ams_generator.pkl", g1_29)
    assert generated.source == "synthetic" and generated.support_foot == "right"


def test_29_to_23_maps_by_name_and_warns_on_moving_locked_joints(real_clip_29, g1_23, tmp_path):
    real_clip_29.save(tmp_path / "real.npz")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        [clip] = import_file(tmp_path / "real.npz", g1_23)
    assert clip.joint_names == g1_23.joint_names
    for j, name in enumerate(g1_23.joint_names):
        source = real_clip_29.joint_names.index(name)
        np.testing.assert_allclose(clip.joint_pos[:, j], real_clip_29.joint_pos[:, source],
                                   atol=1e-6)
    texts = " ".join(str(w.message) for w in caught)
    assert "waist_pitch_joint" in texts  # bends 0.52 rad while carrying the box
    assert all(name in LOCKED_IN_23DOF for name in real_clip_29.joint_names
               if name in texts)


def test_23_to_29_fills_locked_joints_with_zero(g1_23, g1_29, tmp_path):
    from .conftest import standing_clip

    standing_clip(g1_23).save(tmp_path / "stand23.npz")
    [clip] = import_file(tmp_path / "stand23.npz", g1_29)
    for name in LOCKED_IN_23DOF:
        assert np.all(clip.joint_pos[:, g1_29.joint_names.index(name)] == 0.0)


def test_resampling_30_to_50_fps_keeps_duration_and_interpolates(g1_29, tmp_path):
    frames = 31  # one second at 30 fps
    t = np.arange(frames) / 30.0
    dof = np.zeros((frames, 29))
    dof[:, g1_29.joint_names.index("left_knee_joint")] = 0.6 * t
    root = np.stack([0.5 * t, 0 * t, 0.78 + 0 * t], axis=1)
    yaw = 0.4 * t
    rot = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)  # xyzw
    _write_pickle(tmp_path / "slow.pkl", {"root_pos": root, "root_rot": rot, "dof_pos": dof,
                                          "fps": 30})
    [clip] = import_file(tmp_path / "slow.pkl", g1_29, fps=50.0)
    assert clip.fps == 50.0 and clip.frames == 51
    new_t = np.arange(51) / 50.0
    np.testing.assert_allclose(clip.joint_pos[:, g1_29.joint_names.index("left_knee_joint")],
                               0.6 * new_t, atol=1e-6)
    np.testing.assert_allclose(clip.root_pos[:, 0], 0.5 * new_t, atol=1e-6)
    np.testing.assert_allclose(clip.body_ang_vel_w[:, 0, 2], 0.4, atol=1e-4)


class _Exploit:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned",))


def test_restricted_unpickler_refuses_code(tmp_path):
    path = _write_pickle(tmp_path / "evil.pkl", {"root_pos": _Exploit()})
    with pytest.raises(ClipError, match=r"pickle refused, it needs (posix|os)\.system"):
        load_pickle(path)


def test_restricted_unpickler_loads_plain_arrays(tmp_path):
    data = {"a": np.arange(3.0), "b": [1, 2], "c": np.float32(2.5)}
    loaded = load_pickle(_write_pickle(tmp_path / "ok.pkl", data))
    np.testing.assert_array_equal(loaded["a"], data["a"])
    assert loaded["b"] == [1, 2] and loaded["c"] == 2.5
