"""N MuJoCo environments stepped by the C engine on a thread pool (the GIL is released).

State lives in preallocated float32 numpy buffers that torch tensors view without copying. After the
physics substeps each worker computes contact forces (mj_rnePostConstraint) and refreshes
kinematics and velocities at the new state, so observations never lag the physics; the
copies into the buffers follow on the calling thread.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from ams.robot import Robot
from ams.sim.backend import ModelParams, SimState

DECIMATION = 4


class MujocoCpuBackend:
    """CPU MuJoCo backend: one MjData per environment, a model copy per environment only
    when the physical parameters are randomised."""

    def __init__(self, robot: Robot, num_envs: int, threads: int | None = None,
                 decimation: int = DECIMATION, per_env_models: bool = False):
        self.robot = robot
        self.num_envs = num_envs
        self.decimation = decimation
        self.base_model = robot.model
        self.step_dt = float(robot.model.opt.timestep * decimation)
        self.models = ([copy.deepcopy(robot.model) for _ in range(num_envs)] if per_env_models
                       else [robot.model] * num_envs)
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.threads = max(1, min(threads or os.cpu_count() or 1, num_envs))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._chunks = [np.arange(k, num_envs, self.threads) for k in range(self.threads)]
        model = robot.model
        nb = model.nbody - 1
        self._qadr = robot.qpos_adr
        self._vadr = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        self.ctrl = np.zeros((num_envs, model.nu))
        self.qpos = np.zeros((num_envs, model.nq), dtype=np.float32)
        self.qvel = np.zeros((num_envs, model.nv), dtype=np.float32)
        self.xpos = np.zeros((num_envs, nb, 3), dtype=np.float32)
        self.xmat = np.zeros((num_envs, nb, 9), dtype=np.float32)
        self.cvel = np.zeros((num_envs, nb, 6), dtype=np.float32)
        self.com = np.zeros((num_envs, 3), dtype=np.float32)
        self.cfrc = np.zeros((num_envs, nb, 6), dtype=np.float32)
        self._base_gain = model.actuator_gainprm[:, 0].copy()
        self._base_bias = model.actuator_biasprm[:, :3].copy()
        for env, data in enumerate(self.datas):
            mujoco.mj_resetDataKeyframe(self.models[env], data, model.key("default").id)
            self.ctrl[env] = data.ctrl
            self._refresh(env)

    # -- per-environment work ----------------------------------------------------------
    @staticmethod
    def _derive(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Contact forces and kinematics at the state the substeps ended in (mj_step leaves
        them at the state before its last integration). C calls only: run in the pool."""
        mujoco.mj_rnePostConstraint(model, data)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)

    def _copy_out(self, envs) -> None:
        """MjData → the shared float32 buffers. Holds the GIL, so it runs on the caller's
        thread after the pool is done rather than contending with the workers."""
        for env in envs:
            data = self.datas[env]
            self.qpos[env] = data.qpos
            self.qvel[env] = data.qvel
            self.xpos[env] = data.xpos[1:]
            self.xmat[env] = data.xmat[1:]
            self.cvel[env] = data.cvel[1:]
            self.com[env] = data.subtree_com[1]
            self.cfrc[env] = data.cfrc_ext[1:]

    def _refresh(self, env: int) -> None:
        self._derive(self.models[env], self.datas[env])
        self._copy_out((env,))

    def _step_chunk(self, envs: np.ndarray) -> None:
        for env in envs:
            model, data = self.models[env], self.datas[env]
            data.ctrl[:] = self.ctrl[env]
            for _ in range(self.decimation):
                mujoco.mj_step(model, data)
            self._derive(model, data)

    def _run(self, fn, envs_per_worker: list[np.ndarray]) -> None:
        if self._pool is None:
            for envs in envs_per_worker:
                fn(envs)
        else:
            for future in [self._pool.submit(fn, envs) for envs in envs_per_worker]:
                future.result()

    # -- the backend interface -----------------------------------------------------------
    def step(self) -> None:
        self._run(self._step_chunk, self._chunks)
        self._copy_out(range(self.num_envs))

    def bare_physics_step(self) -> None:
        """Only ``mj_step`` × decimation on the same threads: the benchmark's baseline."""
        def chunk(envs: np.ndarray) -> None:
            for env in envs:
                for _ in range(self.decimation):
                    mujoco.mj_step(self.models[env], self.datas[env])
        self._run(chunk, self._chunks)

    def set_targets(self, joint_targets: torch.Tensor) -> None:
        self.ctrl[:] = joint_targets.detach().cpu().numpy()

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        for row, env in enumerate(np.asarray(env_ids)):
            model, data = self.models[env], self.datas[env]
            mujoco.mj_resetData(model, data)
            data.qpos[:] = qpos[row]
            data.qvel[:] = qvel[row]
            data.ctrl[:] = qpos[row][self._qadr]
            self.ctrl[env] = data.ctrl
            mujoco.mj_forward(model, data)
            self._refresh(env)

    def add_root_velocity(self, env_ids: np.ndarray, delta: np.ndarray) -> None:
        for row, env in enumerate(np.asarray(env_ids)):
            self.datas[env].qvel[:6] += delta[row]

    def set_model_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        if self.models[0] is self.models[-1] and self.num_envs > 1:
            raise RuntimeError("model randomisation needs MujocoCpuBackend(per_env_models=True)")
        base = self.base_model
        for row, env in enumerate(np.asarray(env_ids)):
            model = self.models[env]
            model.geom_friction[:, 0] = base.geom_friction[:, 0] * params.friction_scale[row]
            model.body_mass[1:] = base.body_mass[1:] * params.mass_scale[row]
            model.body_ipos[1:] = base.body_ipos[1:] + params.com_offset[row]
            model.actuator_gainprm[:, 0] = self._base_gain * params.kp_scale[row]
            model.actuator_biasprm[:, 1] = self._base_bias[:, 1] * params.kp_scale[row]
            model.actuator_biasprm[:, 2] = self._base_bias[:, 2] * params.kd_scale[row]

    @property
    def state(self) -> SimState:
        qpos = torch.from_numpy(self.qpos)
        qvel = torch.from_numpy(self.qvel)
        pos = torch.from_numpy(self.xpos)
        cvel = torch.from_numpy(self.cvel)
        ang = cvel[..., :3]
        # cvel is the spatial velocity about the subtree CoM; move it to each body origin.
        lin = cvel[..., 3:] + torch.cross(ang, pos - torch.from_numpy(self.com)[:, None], dim=-1)
        return SimState(
            joint_pos=qpos[:, self._qadr],
            joint_vel=qvel[:, self._vadr],
            body_pos_w=pos,
            body_rot_w=torch.from_numpy(self.xmat).reshape(self.num_envs, -1, 3, 3),
            body_lin_vel_w=lin,
            body_ang_vel_w=ang,
            com_w=torch.from_numpy(self.com),
            contact_force=torch.from_numpy(self.cfrc[..., 3:]).norm(dim=-1),
        )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
