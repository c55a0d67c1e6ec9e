"""The base-state filter against MuJoCo's truth, on the simulated IMU and encoders only."""

import mujoco
import numpy as np

from ams.deploy.estimator import BaseEstimator, EstimatorConfig, simulated_imu
from ams.deploy.observation import quat_matrices
from ams.robot.model import derive_after_substeps

ANCHOR = "torso_link"


def _sway(g1_23, estimator: BaseEstimator, seconds: float = 3.0, push_n: float = 30.0,
          hz: float = 1.0) -> dict[str, np.ndarray]:
    """The G1 holding its default pose under PD while a sideways force sways its pelvis,
    the filter fed every physics step; per step the filter's anchor error, its velocity
    error, its pelvis error and how far the pelvis has moved. The gains are ten times the
    project's, under which the G1 cannot stand still unaided."""
    m = mujoco.MjModel.from_xml_path(str(g1_23.mjcf_path))
    m.actuator_gainprm[:, 0] *= 10
    m.actuator_biasprm[:, 1:3] *= 10
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    d.ctrl[:] = d.qpos[g1_23.qpos_adr]
    derive_after_substeps(m, d)
    vadr = m.jnt_dofadr[m.actuator_trnid[:, 0]]
    anchor = g1_23.body_index(ANCHOR) + 1
    start = d.qpos[:3].copy()
    estimator.reset(quat_matrices(d.qpos[3:7]), d.qpos[g1_23.qpos_adr], d.qpos[:2],
                    d.qvel[:3])
    rows = []
    for k in range(int(seconds / m.opt.timestep)):
        d.xfrc_applied[1, 1] = push_n * np.sin(2 * np.pi * hz * k * m.opt.timestep)
        mujoco.mj_step(m, d)
        quat, gyro, accel = simulated_imu(m, d)
        estimator.update(m.opt.timestep, quat_matrices(quat), gyro, accel,
                         d.qpos[g1_23.qpos_adr], d.qvel[vadr], d.actuator_force)
        mujoco.mj_kinematics(m, d)
        estimate = estimator.estimate()
        truth_v = quat_matrices(d.qpos[3:7]).T @ d.qvel[:3]
        rows.append((np.linalg.norm(estimate.anchor_pos - d.xpos[anchor]),
                     np.linalg.norm(estimate.base_lin_vel_b - truth_v),
                     np.linalg.norm(estimator.x[0:3] - d.qpos[:3]),
                     np.linalg.norm(d.qpos[:2] - start[:2])))
    return dict(zip(("anchor", "velocity", "pelvis", "sway"), np.array(rows).T, strict=True))


def test_the_filter_follows_a_swaying_pelvis_from_the_imu_and_the_legs(g1_23):
    run = _sway(g1_23, BaseEstimator(g1_23, ANCHOR))
    assert run["sway"].max() > 0.01  # the pelvis really moved ...
    assert run["anchor"].max() < 0.01 and run["velocity"].mean() < 0.02  # ... and it followed


def test_without_the_legs_the_accelerometer_alone_drifts(g1_23):
    """The same sway with no foot ever trusted: the legs are what hold the estimate."""
    alone = EstimatorConfig(min_stance_share=2.0, stance_speed_gate=None, accel_noise=0.05)
    assert _sway(g1_23, BaseEstimator(g1_23, ANCHOR, alone))["pelvis"].max() > 0.02
