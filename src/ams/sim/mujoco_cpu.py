"""N MuJoCo environments stepped by the C engine on a thread pool (the GIL is released).

State lives in preallocated float32 numpy buffers that torch tensors view without copying.
Workers (the calling thread among them) make only MuJoCo calls: the physics substeps, then
kinematics and velocities at the new state, so observations never lag the physics. The
GIL-held copies into the buffers follow on the calling thread. Contact forces are those of
the last constraint solve.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from ams.robot import Robot
from ams.robot.model import DECIMATION, derive_after_substeps
from ams.sim.backend import ModelParams, SimState, check_latency

# Sensors whose evaluation makes MuJoCo compute cfrc_ext (mj_rnePostConstraint).
CFRC_SENSORS = [int(t) for t in (
    mujoco.mjtSensor.mjSENS_ACCELEROMETER, mujoco.mjtSensor.mjSENS_FORCE,
    mujoco.mjtSensor.mjSENS_TORQUE, mujoco.mjtSensor.mjSENS_FRAMELINACC,
    mujoco.mjtSensor.mjSENS_FRAMEANGACC)]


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
        # The calling thread steps environments itself: a thread that blocks while others
        # work wakes up to cold caches (on a VM, a descheduled vCPU), and the task maths that
        # follows the physics on it ran 2-3x slower than on a thread kept busy.
        self._pool = ThreadPoolExecutor(self.threads - 1) if self.threads > 1 else None
        model = robot.model
        nb = model.nbody - 1
        self._qadr = robot.qpos_adr
        self._vadr = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        self.ctrl = np.zeros((num_envs, model.nu))
        # Per env, the physics substeps into each period before its new PD targets act
        # (set_command_latency); the targets before them hold until then.
        self.latency = np.zeros(num_envs, dtype=np.int64)
        self.qpos = np.zeros((num_envs, model.nq), dtype=np.float32)
        self.qvel = np.zeros((num_envs, model.nv), dtype=np.float32)
        self.xpos = np.zeros((num_envs, nb, 3), dtype=np.float32)
        self.xmat = np.zeros((num_envs, nb, 9), dtype=np.float32)
        self.cvel = np.zeros((num_envs, nb, 6), dtype=np.float32)
        self.com = np.zeros((num_envs, 3), dtype=np.float32)
        self.cfrc = np.zeros((num_envs, nb, 6), dtype=np.float32)
        # mj_sensorAcc runs mj_rnePostConstraint itself for these sensors (the G1's IMU has
        # an accelerometer), so after mj_step or mj_forward cfrc_ext is already current.
        self._sensors_compute_cfrc = bool(np.isin(model.sensor_type, CFRC_SENSORS).any())
        self._base_gain = model.actuator_gainprm[:, 0].copy()
        self._base_bias = model.actuator_biasprm[:, :3].copy()
        # MjData arrays are fixed views into each data's memory: take them once, not per copy.
        self._views = [(d.qpos, d.qvel, d.xpos[1:], d.xmat[1:], d.cvel[1:], d.subtree_com[1],
                        d.cfrc_ext[1:]) for d in self.datas]
        self._ctrl_views = [d.ctrl for d in self.datas]
        self._buffers = (self.qpos, self.qvel, self.xpos, self.xmat, self.cvel, self.com,
                         self.cfrc)
        self.raw = tuple(torch.from_numpy(b) for b in self._buffers)
        # A list: step() appends every robot's integration state (pose, velocity, PD
        # targets, warm start, applied forces) before its substeps, so that `ams bench
        # train` can time the same physics bare. None: nothing recorded.
        self.recorded: list[np.ndarray] | None = None
        self._joint_qpos = torch.as_tensor(self._qadr, dtype=torch.long)
        self._joint_qvel = torch.as_tensor(self._vadr, dtype=torch.long)
        # A full integration state (time 0, no warm start, no applied forces) that a reset
        # fills with qpos, qvel and ctrl: one mj_setState instead of mj_resetData's clearing.
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(model, self._state_spec)
        self._state_template = np.zeros(self._state_size)
        self._state_slices = self._integration_slices(model)
        for env, data in enumerate(self.datas):
            mujoco.mj_resetDataKeyframe(self.models[env], data, model.key("default").id)
            if env == 0:
                mujoco.mj_getState(model, data, self._state_template, self._state_spec)
            self.ctrl[env] = data.ctrl
            self._refresh(env)

    # -- per-environment work ----------------------------------------------------------
    def _derive(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        derive_after_substeps(model, data, contact_forces=not self._sensors_compute_cfrc)

    def _copy_out(self, envs) -> None:
        """MjData → the shared float32 buffers. Holds the GIL, so it runs on the caller's
        thread after the pool is done rather than contending with the workers."""
        buffers, views = self._buffers, self._views
        for env in envs:
            for buffer, view in zip(buffers, views[env], strict=True):
                buffer[env] = view

    def _refresh(self, env: int) -> None:
        self._derive(self.models[env], self.datas[env])
        self._copy_out((env,))

    def _substeps(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        # One call for all substeps: the controls hold over a policy period, and each
        # Python→C call is a GIL release and re-acquire that the other workers wait on.
        mujoco.mj_step(model, data, self.decimation)

    def _physics_one(self, env: int) -> None:
        """Only the substeps (the benchmark's baseline)."""
        self._substeps(self.models[env], self.datas[env])

    def _step_one(self, env: int) -> None:
        """Substeps and kinematics: MuJoCo calls only, which release the GIL. Controls and
        copies, which hold it, stay on the calling thread: in the workers they contended
        for the GIL and cost several times their own time."""
        model, data = self.models[env], self.datas[env]
        late = int(self.latency[env])
        if late:
            mujoco.mj_step(model, data, late)
            data.ctrl[:] = self.ctrl[env]
            mujoco.mj_step(model, data, self.decimation - late)
        else:
            self._substeps(model, data)
        self._derive(model, data)

    def _run(self, fn, alongside: Callable[[], object] | None = None) -> None:
        """``fn(env)`` for every environment, the calling thread and the pool's threads
        each taking the next environment not yet taken. A fixed split waited for whichever
        thread the VM had descheduled; taking work as it comes lets the awake thread do more.
        (Drawing from one range iterator is atomic under the GIL.) ``alongside`` runs on
        the calling thread first, while the pool's threads have started on the robots."""
        envs = iter(range(self.num_envs))

        def work() -> None:
            for env in envs:
                fn(env)

        futures = [self._pool.submit(work) for _ in range(self.threads - 1)] \
            if self._pool else []
        try:
            if alongside is not None:
                alongside()
            work()
        finally:  # never return (or raise, e.g. on Ctrl-C) while a worker still steps
            for future in futures:
                future.result()

    # -- the backend interface -----------------------------------------------------------
    def step(self, alongside: Callable[[], object] | None = None) -> None:
        for view, row, late in zip(self._ctrl_views, self.ctrl, self.latency, strict=True):
            if not late:  # a late env's worker sets them after its first substeps
                view[:] = row
        if self.recorded is not None:
            self.recorded.append(self.integration_states())
        self._run(self._step_one, alongside)
        self._copy_out(range(self.num_envs))

    def bare_physics_step(self) -> None:
        """Only ``mj_step`` × decimation on the same threads: the benchmark's baseline."""
        self._run(self._physics_one)

    def set_targets(self, joint_targets: torch.Tensor) -> None:
        self.ctrl[:] = joint_targets.numpy(force=True)

    def set_command_latency(self, env_ids: np.ndarray, substeps: np.ndarray) -> None:
        self.latency[np.asarray(env_ids)] = check_latency(substeps, self.decimation)

    @staticmethod
    def _integration_slices(model: mujoco.MjModel) -> dict[str, slice]:
        """Where qpos, qvel and ctrl sit in an mjSTATE_INTEGRATION vector (the state's
        fields are laid out in mjtState bit order)."""
        slices, offset = {}, 0
        for bit in range(int(mujoco.mjtState.mjNSTATE)):
            element = mujoco.mjtState(1 << bit)
            if not int(element) & int(mujoco.mjtState.mjSTATE_INTEGRATION):
                continue
            size = mujoco.mj_stateSize(model, element)
            slices[element.name] = slice(offset, offset + size)
            offset += size
        return {"qpos": slices["mjSTATE_QPOS"], "qvel": slices["mjSTATE_QVEL"],
                "ctrl": slices["mjSTATE_CTRL"]}

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        env_ids = np.asarray(env_ids)
        states = np.tile(self._state_template, (len(env_ids), 1))
        where = self._state_slices
        states[:, where["qpos"]] = qpos
        states[:, where["qvel"]] = qvel
        states[:, where["ctrl"]] = qpos[:, self._qadr]
        self.ctrl[env_ids] = states[:, where["ctrl"]]
        for row, env in enumerate(env_ids):
            model, data = self.models[env], self.datas[env]
            mujoco.mj_setState(model, data, states[row], self._state_spec)
            mujoco.mj_forward(model, data)
            if not self._sensors_compute_cfrc:
                mujoco.mj_rnePostConstraint(model, data)
        self._copy_out(env_ids)

    def set_root_wrench(self, wrench: np.ndarray) -> None:
        """World force and torque (N, 6) on the root body, held until changed."""
        for env, data in enumerate(self.datas):
            data.xfrc_applied[1] = wrench[env]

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

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Every robot's full integration state (incl. the solver's warm start) and the
        task-facing buffers as they are: restoring both continues the run bit for bit."""
        out = {"integration": torch.from_numpy(self.integration_states()),
               "ctrl": torch.from_numpy(self.ctrl.copy()),
               "latency": torch.from_numpy(self.latency.copy())}
        out.update({f"buffer{i}": torch.from_numpy(b.copy()) for i, b in enumerate(self._buffers)})
        return out

    def integration_states(self) -> np.ndarray:
        """(N, ·) every robot's mjSTATE_INTEGRATION: all that its next mj_step reads."""
        states = np.zeros((self.num_envs, self._state_size))
        for env, data in enumerate(self.datas):
            mujoco.mj_getState(self.models[env], data, states[env], self._state_spec)
        return states

    def set_integration_states(self, states: np.ndarray) -> None:
        """Put every robot in the state ``integration_states`` returned (the task-facing
        buffers are left as they are)."""
        for env, data in enumerate(self.datas):
            mujoco.mj_setState(self.models[env], data, states[env], self._state_spec)

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        states = state["integration"].numpy()
        if states.shape != (self.num_envs, self._state_size):
            raise ValueError(f"simulator state of shape {tuple(states.shape)}, expected "
                             f"{(self.num_envs, self._state_size)}")
        self.set_integration_states(states)
        self.ctrl[:] = state["ctrl"].numpy()
        # A state saved before command latency existed had none.
        self.latency[:] = state["latency"].numpy() if "latency" in state else 0
        for i, buffer in enumerate(self._buffers):  # in place: the torch views stay valid
            buffer[:] = state[f"buffer{i}"].numpy()

    @property
    def state(self) -> SimState:
        return self.state_from(self.raw)

    def state_from(self, raw: tuple[torch.Tensor, ...]) -> SimState:
        """The task's view of the buffers: torch maths only, so it runs inside the task's
        compiled step."""
        qpos, qvel, pos, xmat, cvel, com, cfrc = raw
        ang = cvel[..., :3]
        # cvel is the spatial velocity about the subtree CoM; move it to each body origin.
        lin = cvel[..., 3:] + torch.cross(ang, pos - com[:, None], dim=-1)
        return SimState(
            # The buffers' device (a no-op where they are): the task's maths can be
            # checked on another device than the one this backend steps.
            joint_pos=qpos[:, self._joint_qpos.to(qpos.device)],
            joint_vel=qvel[:, self._joint_qvel.to(qvel.device)],
            body_pos_w=pos,
            body_rot_w=xmat.reshape(xmat.shape[0], -1, 3, 3),
            body_lin_vel_w=lin,
            body_ang_vel_w=ang,
            com_w=com,
            contact_force=cfrc[..., 3:].norm(dim=-1),
        )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
