import json

import mujoco
import numpy as np
import pytest

from ams.errors import AmsError
from ams.robot import LOCKED_IN_23DOF, load_robot
from ams.robot.kinematics import forward_kinematics

from .conftest import run_ams


def test_variants_have_the_published_joint_sets(g1_23, g1_29):
    assert g1_23.num_dof == 23 and g1_29.num_dof == 29
    assert set(g1_29.joint_names) - set(g1_23.joint_names) == set(LOCKED_IN_23DOF)
    assert g1_23.body_names[0] == "pelvis"
    assert g1_23.foot_bodies == ("left_ankle_roll_link", "right_ankle_roll_link")
    assert 30.0 < g1_23.mass_kg < 36.0


def test_pd_gains_follow_armature_natural_frequency_rule(g1_23):
    omega = 2 * np.pi * 10
    np.testing.assert_allclose(g1_23.kp, g1_23.armature * omega**2, rtol=1e-5)
    np.testing.assert_allclose(g1_23.kd, 2 * 2.0 * g1_23.armature * omega, rtol=1e-5)
    kp = dict(zip(g1_23.joint_names, g1_23.kp, strict=True))
    assert kp["left_hip_pitch_joint"] == pytest.approx(40.18, abs=0.05)
    assert kp["left_knee_joint"] == pytest.approx(99.10, abs=0.05)
    assert kp["left_ankle_pitch_joint"] == pytest.approx(28.50, abs=0.05)


def test_scene_file_is_what_the_simulator_loads(g1_23):
    model = mujoco.MjModel.from_xml_path(str(g1_23.mjcf_path))
    assert model.nu == 23 and model.opt.timestep == pytest.approx(0.005)
    assert model.geom("floor").type == mujoco.mjtGeom.mjGEOM_PLANE
    for a in range(model.nu):
        joint = model.actuator_trnid[a, 0]
        assert model.dof_armature[model.jnt_dofadr[joint]] > 0
        assert model.actuator_forcerange[a, 1] > 0
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], g1_23.kp)


def test_pd_targets_beyond_a_joint_limit_give_the_full_torque(g1_23):
    """The motor drivers take any q target: a joint near its limit still gets kp·(u − q)
    towards it, up to the effort limit (a target clamped to the range gave the stance ankle
    roll 8 of its 50 N·m and one-leg balance failed)."""
    model = g1_23.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("default").id)
    a = g1_23.joint_names.index("left_ankle_roll_joint")
    low, high = g1_23.joint_limits[a]
    data.qpos[g1_23.qpos_adr[a]] = high - 0.03
    data.ctrl[:] = data.qpos[g1_23.qpos_adr]
    data.ctrl[a] = high + 0.5
    mujoco.mj_forward(model, data)
    expected = min(g1_23.kp[a] * 0.53, g1_23.effort_limit[a])
    assert data.actuator_force[a] == pytest.approx(expected, rel=1e-3)
    assert expected > 10 * g1_23.kp[a] * 0.03


def test_stiff_limits_halve_how_far_a_driven_ankle_sinks_past_its_stop(g1_23):
    """MuJoCo's joint limits are soft constraints: an ankle driven into its stop at its
    full 50 N·m goes 0.33 rad past (measured); `stiffen_joint_limits` (ams play and ams
    robot sim --stiff-limits) makes the stop the stiffest MuJoCo keeps stable: 0.15."""
    from ams.robot.model import stiffen_joint_limits

    ankle = g1_23.joint_names.index("left_ankle_pitch_joint")
    past = {}
    for stiff in (False, True):
        model = mujoco.MjModel.from_xml_path(str(g1_23.mjcf_path))
        if stiff:
            stiffen_joint_limits(model)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("default").id)
        data.ctrl[ankle] += 3.0
        q = []
        for _ in range(100):  # 0.5 s
            mujoco.mj_step(model, data)
            q.append(data.qpos[g1_23.qpos_adr[ankle]])
            assert np.isfinite(data.qpos).all()
        assert data.actuator_force[ankle] == pytest.approx(g1_23.effort_limit[ankle])
        past[stiff] = max(q) - g1_23.joint_limits[ankle, 1]
    assert past[False] > 0.2 and 0.0 < past[True] < 0.6 * past[False]


def test_default_pose_stands_on_the_floor_under_pd(g1_23):
    """Physics: from the keyframe, PD on the default pose keeps both feet on the floor."""
    model = g1_23.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("default").id)
    floor = model.geom("floor").id
    for _ in range(60):  # 0.3 s
        mujoco.mj_step(model, data)
    touching = set()
    for c in data.contact[: data.ncon]:
        other = c.geom2 if c.geom1 == floor else c.geom1 if c.geom2 == floor else None
        if other is not None:
            touching.add(model.body(model.geom_bodyid[other]).name)
    assert touching == set(g1_23.foot_bodies)


def test_forward_kinematics_is_batched_and_translation_equivariant(g1_23):
    frames = 5
    root = np.tile(g1_23.default_root_pos, (frames, 1)) + np.arange(frames)[:, None] * [0.1, 0, 0]
    quat = np.tile([1.0, 0, 0, 0], (frames, 1))
    joints = np.tile(g1_23.default_joint_pos, (frames, 1))
    kin = forward_kinematics(g1_23, root, quat, joints)
    assert kin.body_pos.shape == (frames, len(g1_23.body_names), 3)
    np.testing.assert_allclose(kin.body_pos[:, 0], root)
    np.testing.assert_allclose(kin.body_pos - kin.body_pos[:1], np.broadcast_to(
        (root - root[:1])[:, None], kin.body_pos.shape), atol=1e-12)
    # Symmetric default pose: CoM midway between the feet in y, feet on the floor.
    assert abs(kin.com[0, 1] - kin.foot_pos[0, :, 1].mean()) < 0.01
    assert np.all(np.abs(kin.foot_pos[..., 2]) < 0.01)


def test_unknown_robot_is_a_clear_error():
    with pytest.raises(AmsError, match="unknown robot 'g1_99dof'"):
        load_robot("g1_99dof")


def test_cli_robot_info_json_prints_one_object():
    result = run_ams("robot", "info", "--robot", "g1_23dof", "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    for key in ("robot", "mjcf_path", "num_dof", "joint_names", "body_names", "mass_kg",
                "foot_bodies", "default_joint_pos", "kp", "kd", "effort_limit"):
        assert key in info
    assert info["num_dof"] == len(info["joint_names"]) == len(info["kp"]) == 23
    assert info["mjcf_path"].startswith("/")
