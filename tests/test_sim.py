"""The CPU MuJoCo backend against MuJoCo's own functions."""

import copy
import json

import mujoco
import numpy as np
import pytest
import torch

from ams.sim import MujocoCpuBackend

from .conftest import run_ams


def _moving_start(robot, n):
    rng = np.random.default_rng(0)
    qpos = np.tile(robot.model.key("default").qpos, (n, 1))
    qvel = rng.normal(0, 0.5, (n, robot.model.nv))
    return qpos, qvel


def test_body_velocities_match_mj_object_velocity(g1_23):
    backend = MujocoCpuBackend(g1_23, 3, threads=2)
    qpos, qvel = _moving_start(g1_23, 3)
    backend.reset(np.arange(3), qpos, qvel)
    backend.step()
    state = backend.state
    model = g1_23.model
    for env, data in enumerate(backend.datas):
        mujoco.mj_forward(model, data)
        for body in range(1, model.nbody):
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)
            np.testing.assert_allclose(state.body_ang_vel_w[env, body - 1], vel[:3], atol=1e-4)
            np.testing.assert_allclose(state.body_lin_vel_w[env, body - 1], vel[3:], atol=1e-4)
        np.testing.assert_allclose(state.body_pos_w[env], data.xpos[1:], atol=1e-5)


def test_standing_robot_feels_its_weight_on_the_feet(g1_23):
    backend = MujocoCpuBackend(g1_23, 2, threads=1)
    backend.set_targets(torch.tensor(np.tile(g1_23.default_joint_pos, (2, 1))))
    for _ in range(10):
        backend.step()
    force = backend.state.contact_force
    feet = [g1_23.body_index(b) for b in g1_23.foot_bodies]
    weight = g1_23.mass_kg * 9.81
    assert np.allclose(force[:, feet].sum(-1), weight, rtol=0.25)
    others = [b for b in range(force.shape[1]) if b not in feet]
    assert float(force[:, others].max()) < 1.0


def test_recorded_steps_replay_to_the_same_physics(g1_23):
    """`ams bench train` times a rollout's physics bare from what step() recorded: the
    recording must carry all the next substeps read (PD targets, warm start, velocities)."""
    qpos, qvel = _moving_start(g1_23, 3)
    rollout = MujocoCpuBackend(g1_23, 3, threads=2)
    rollout.reset(np.arange(3), qpos, qvel)
    rollout.recorded = []
    targets = np.tile(g1_23.default_joint_pos, (3, 1))
    after = []
    for k in range(3):  # new PD targets every step, as a policy sends them
        rollout.set_targets(torch.tensor(targets + 0.1 * np.sin(k + np.arange(3))[:, None]))
        rollout.step()
        after.append([d.qpos.copy() for d in rollout.datas])
    replay = MujocoCpuBackend(g1_23, 3, threads=1)
    for states, expected in zip(rollout.recorded, after, strict=True):
        replay.set_integration_states(states)
        replay.bare_physics_step()
        for data, qpos_after in zip(replay.datas, expected, strict=True):
            np.testing.assert_array_equal(data.qpos, qpos_after)


@pytest.mark.parametrize("threads", [1, 2])
def test_work_alongside_a_step_runs_once_before_it_ends_and_leaves_the_physics(g1_23,
                                                                               threads):
    """The trainer runs the critic beside the physics (SimBackend.step's ``alongside``):
    it is called once, while the step is under way (the task's buffers still hold the
    state before it), and the robots end where a step without it leaves them."""
    qpos, qvel = _moving_start(g1_23, 4)
    plain, beside = (MujocoCpuBackend(g1_23, 4, threads=threads) for _ in range(2))
    targets = torch.tensor(np.tile(g1_23.default_joint_pos, (4, 1)) + 0.1)
    for backend in (plain, beside):
        backend.reset(np.arange(4), qpos, qvel)
        backend.set_targets(targets)
    before = beside.qpos.copy()
    seen: list[np.ndarray] = []
    plain.step()
    beside.step(alongside=lambda: seen.append(beside.qpos.copy()))
    assert len(seen) == 1
    np.testing.assert_array_equal(seen[0], before)
    for a, b in zip(plain.raw, beside.raw, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not np.array_equal(beside.qpos, before)


def test_an_interrupted_alongside_raises_once_the_workers_are_done(g1_23):
    """Ctrl-C in the work beside the physics must not leave the pool's thread stepping
    robots while the trainer saves its checkpoint: the step waits for it, then raises."""
    backend = MujocoCpuBackend(g1_23, 16, threads=2)
    start = [d.time for d in backend.datas]

    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        backend.step(alongside=interrupted)
    # The calling thread stepped none; the pool's thread took every robot and is done.
    assert all(d.time > t for d, t in zip(backend.datas, start, strict=True))
    backend.close()


def test_threads_do_not_change_the_physics(g1_23):
    qpos, qvel = _moving_start(g1_23, 4)
    results = []
    for threads in (1, 2):
        backend = MujocoCpuBackend(g1_23, 4, threads=threads)
        backend.reset(np.arange(4), qpos, qvel)
        for _ in range(5):
            backend.step()
        results.append(backend.qpos.copy())
        backend.close()
    np.testing.assert_array_equal(results[0], results[1])


def test_reset_matches_a_fresh_mujoco_reset_and_contact_forces_are_current(g1_23):
    """A reset (mj_setState, no mj_resetData) leaves what a fresh MjData would show, and
    after a step the contact forces equal MuJoCo's own mj_rnePostConstraint."""
    backend = MujocoCpuBackend(g1_23, 2, threads=2)
    backend.set_targets(torch.tensor(np.tile(g1_23.default_joint_pos, (2, 1))))
    for _ in range(5):  # leave warm starts, time and contacts behind
        backend.step()
    qpos, qvel = _moving_start(g1_23, 1)
    backend.reset(np.array([1]), qpos, qvel)
    model = g1_23.model
    fresh = mujoco.MjData(model)
    fresh.qpos[:], fresh.qvel[:] = qpos[0], qvel[0]
    fresh.ctrl[:] = qpos[0][g1_23.qpos_adr]
    mujoco.mj_forward(model, fresh)
    mujoco.mj_rnePostConstraint(model, fresh)
    data = backend.datas[1]
    assert data.time == 0.0 and not data.qacc_warmstart.any()
    np.testing.assert_allclose(backend.xpos[1], fresh.xpos[1:], atol=1e-5)
    np.testing.assert_allclose(backend.cvel[1], fresh.cvel[1:], atol=1e-4)
    np.testing.assert_allclose(backend.cfrc[1], fresh.cfrc_ext[1:], atol=1e-3)
    np.testing.assert_allclose(backend.ctrl[1], fresh.ctrl)
    twins = [mujoco.MjData(model) for _ in backend.datas]
    for twin, data in zip(twins, backend.datas, strict=True):
        mujoco.mj_copyData(twin, model, data)
    backend.step()
    for env, twin in enumerate(twins):
        for _ in range(backend.decimation):
            mujoco.mj_step(model, twin)
        mujoco.mj_rnePostConstraint(model, twin)  # the last solve's forces, made explicit
        np.testing.assert_allclose(backend.cfrc[env], twin.cfrc_ext[1:], atol=1e-3)


@pytest.mark.slow
def test_bench_sim_prints_one_json_object() -> None:
    result = run_ams("bench", "sim", "--json", "--num-envs", "4", "--seconds", "0.3",
                     "--no-compile")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["num_envs"] == 4 and data["rounds"] >= 3 and not data["compiled"]
    assert data["task_env_steps_per_s"] > 0 and data["physics_env_steps_per_s"] > 0
    assert data["ratio"] > 0 and data["warm_op_us"] > 0 and data["op_after_physics_us"] > 0


def test_a_late_command_acts_after_its_latency_substeps(g1_23):
    """Each env's new targets act its latency's physics steps into the period, the previous
    ones holding until then: as MuJoCo stepped by hand, bit for bit; a saved state keeps
    the latencies."""
    n, latency = 3, np.array([0, 1, 3])
    backend = MujocoCpuBackend(g1_23, n, threads=2)
    qpos, qvel = _moving_start(g1_23, n)
    backend.reset(np.arange(n), qpos, qvel)
    backend.set_command_latency(np.arange(n), latency)
    by_hand = [copy.deepcopy(d) for d in backend.datas]
    default = torch.tensor(np.tile(g1_23.default_joint_pos, (n, 1)))
    for period in range(3):
        targets = default + 0.2 * (period + 1)
        backend.set_targets(targets)
        backend.step()
        for env, data in enumerate(by_hand):
            mujoco.mj_step(g1_23.model, data, int(latency[env]))
            data.ctrl[:] = targets[env].numpy()
            mujoco.mj_step(g1_23.model, data, backend.decimation - int(latency[env]))
    np.testing.assert_array_equal(backend.qpos, np.stack([d.qpos for d in by_hand]
                                                          ).astype(np.float32))
    restored = MujocoCpuBackend(g1_23, n, threads=1)
    restored.load_state_dict(backend.state_dict())
    np.testing.assert_array_equal(restored.latency, latency)
    with pytest.raises(ValueError, match="0 to 3 substeps"):
        backend.set_command_latency(np.arange(1), np.array([backend.decimation]))
    backend.close()
    restored.close()
