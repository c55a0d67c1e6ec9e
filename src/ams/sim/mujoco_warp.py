"""N environments as the worlds of one MuJoCo Warp model, behind the same SimBackend
protocol as the C backend (ams.sim.mujoco_cpu), so the task code does not change.

The state lives in Warp's own arrays; the task reads them as torch tensors that share their
memory (``warp.to_torch``), on the device they live on. One policy period is the physics
substeps followed by kinematics and velocities at the new state, as on the C backend (so
observations never lag the physics); contact forces (``cfrc_ext``) are those of the last
constraint solve, which `forward` computes because the G1's IMU has an accelerometer. On
CUDA the period runs as one captured CUDA graph. On Warp's CPU device every kernel runs
its worlds one after another: correct (the parity test runs there), not fast.

Randomised physical parameters use Warp's batched model fields (one row per world) for the
same fields the C backend changes per model copy.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

import mujoco
import numpy as np
import torch

from ams.robot import Robot
from ams.robot.model import DECIMATION
from ams.sim.backend import ModelParams, SimState, check_latency
from ams.task.rotations import quat_to_matrix

# The model fields a domain randomiser changes, batched one row per world when asked for.
RANDOMISED_FIELDS = ("geom_friction", "body_mass", "body_ipos", "actuator_gainprm",
                     "actuator_biasprm")
# Per-world capacities: a G1 on flat ground touches it with ≤ 8 foot contacts standing and
# ~20-30 geoms lying down; every contact takes 4 rows (pyramidal cone, condim 3), plus
# joint limits. Beyond these MJWarp drops contacts (it warns), so they are generous.
NCONMAX = 64
NJMAX = 384


def warp_available() -> bool:
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except ImportError:
        return False
    return True


class MujocoWarpBackend:
    """MuJoCo Warp backend: one world per environment on one device."""

    def __init__(self, robot: Robot, num_envs: int, device: str = "cpu",
                 decimation: int = DECIMATION, per_env_models: bool = False,
                 nconmax: int = NCONMAX, njmax: int = NJMAX):
        import mujoco_warp as mjw
        import warp as wp

        # Warp's start-up banner and module-load lines would land in `--json` output.
        wp.config.log_level = wp.LOG_WARNING
        wp.init()
        self._wp, self._mjw = wp, mjw
        self.robot = robot
        self.num_envs = num_envs
        self.decimation = decimation
        self.device = wp.get_device(device)
        model = robot.model
        self.step_dt = float(model.opt.timestep * decimation)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("default").id)
        mujoco.mj_forward(model, data)
        batch = {f: num_envs for f in RANDOMISED_FIELDS} if per_env_models else None
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(model, batch_sizes=batch)
            self.d = mjw.put_data(model, data, nworld=num_envs, nconmax=nconmax, njmax=njmax)
        self.per_env_models = per_env_models
        self._qadr = robot.qpos_adr
        self._vadr = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        self._joint_qpos = torch.as_tensor(self._qadr, dtype=torch.long,
                                           device=self.torch_device)
        self._joint_qvel = torch.as_tensor(self._vadr, dtype=torch.long,
                                           device=self.torch_device)
        view = self._torch
        d = self.d
        self._qpos, self._qvel, self._ctrl = view(d.qpos), view(d.qvel), view(d.ctrl)
        self._xfrc = view(d.xfrc_applied)
        self._cfrc = view(d.cfrc_ext)
        # The task's buffers: Warp's arrays themselves, updated in place by every step.
        # Orientations as quaternions: mujoco-warp 4.1 keeps no body matrices (xmat).
        self.raw: tuple[torch.Tensor, ...] = (
            self._qpos, self._qvel, view(d.xpos), view(d.xquat), view(d.cvel),
            view(d.subtree_com), self._cfrc)
        self._base = {f: view(getattr(self.m, f)).clone() for f in RANDOMISED_FIELDS}
        self._period_graph: Any = None
        # Command latency (set_command_latency): per world the substeps before its new
        # targets act, and once any world has one, each substep's targets (decimation, N,
        # nu) that the period copies into ctrl before that substep.
        self._latency = torch.zeros(num_envs, dtype=torch.long, device=self.torch_device)
        self._late: torch.Tensor | None = None  # (decimation, N, 1): substep before latency
        self._schedule: torch.Tensor | None = None
        self._schedule_wp: Any = None
        self._reset_mask = wp.zeros(num_envs, dtype=bool, device=self.device)

    # -- device plumbing ---------------------------------------------------------------
    @property
    def torch_device(self) -> torch.device:
        return torch.device("cuda", self.device.ordinal) if self.device.is_cuda \
            else torch.device("cpu")

    @contextlib.contextmanager
    def _device_work(self) -> Iterator[None]:
        """Warp's kernels on this backend's device, ordered with torch's work there: on
        CUDA, Warp's stream first waits for what torch queued (PD targets, reset states),
        and torch's stream then waits for Warp's (the task reads the new state); each on
        its own stream otherwise, a read could overtake a write. A host device runs both
        in program order."""
        wp = self._wp
        with wp.ScopedDevice(self.device):
            if not self.device.is_cuda:
                yield
                return
            warp_stream = wp.get_stream(self.device)
            torch_stream = wp.stream_from_torch(torch.cuda.current_stream(self.torch_device))
            warp_stream.wait_stream(torch_stream)
            yield
            torch_stream.wait_stream(warp_stream)

    def _torch(self, array: Any) -> torch.Tensor:
        """A torch view of a Warp array (no copy); vector and matrix elements unrolled."""
        return self._wp.to_torch(array)

    def _run_period(self) -> None:
        from mujoco_warp._src import smooth  # kinematics, com_pos, com_vel: no public alias

        mjw, m, d = self._mjw, self.m, self.d
        for substep in range(self.decimation):
            if self._schedule_wp is not None:
                self._wp.copy(d.ctrl, self._schedule_wp[substep])
            mjw.step(m, d)
        # Kinematics and velocities at the state the substeps ended in (step leaves them
        # at the state before its last integration): mj_kinematics, mj_comPos, mj_comVel,
        # as the C backend's derive_after_substeps.
        smooth.kinematics(m, d)
        smooth.com_pos(m, d)
        smooth.com_vel(m, d)

    # -- the backend interface -----------------------------------------------------------
    def step(self, alongside: Callable[[], object] | None = None) -> None:
        self._launch_period()
        if alongside is not None:
            # After the launch: on CUDA its kernels queue behind the physics (torch's stream
            # waits for Warp's), while their launches here overlap the GPU's work.
            alongside()

    def _launch_period(self) -> None:
        wp = self._wp
        with self._device_work():
            if not self.device.is_cuda:
                self._run_period()
                return
            if self._period_graph is None:
                self._run_period()  # compiles the kernels before capturing them
                with wp.ScopedCapture() as capture:
                    self._run_period()
                self._period_graph = capture.graph
                return
            wp.capture_launch(self._period_graph)

    def bare_physics_step(self) -> None:
        """Only the substeps: the benchmark's baseline."""
        with self._device_work():
            for _ in range(self.decimation):
                self._mjw.step(self.m, self.d)

    def set_targets(self, joint_targets: torch.Tensor) -> None:
        if self._schedule is None or self._late is None:  # both exist once any world is late
            self._ctrl.copy_(joint_targets)
            return
        self._schedule.copy_(torch.where(self._late, self._ctrl[None], joint_targets[None]))

    def set_command_latency(self, env_ids: np.ndarray, substeps: np.ndarray) -> None:
        dev = self.torch_device
        ids = torch.as_tensor(np.asarray(env_ids), dtype=torch.long, device=dev)
        self._latency[ids] = torch.as_tensor(check_latency(substeps, self.decimation),
                                             device=dev)
        if self._schedule is None and bool((self._latency > 0).any()):
            self._schedule = torch.zeros((self.decimation, *self._ctrl.shape),
                                         dtype=self._ctrl.dtype, device=dev)
            self._schedule_wp = self._wp.from_torch(self._schedule)
            self._period_graph = None  # captured again, with the per-substep copies
        if self._schedule is not None:  # derived here, where latency changes, not per step
            substep = torch.arange(self.decimation, device=dev)
            self._late = (substep[:, None] < self._latency[None, :])[..., None]

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """The C backend's reset: time 0, no warm start, no applied forces, the given
        pose and velocity, PD targets at the pose; then forward dynamics for those worlds.
        `forward` runs on every world, so the contact forces of the others are put back:
        theirs stay those of their last step, as on the C backend."""
        mjw = self._mjw
        ids = torch.as_tensor(np.asarray(env_ids), dtype=torch.long, device=self.torch_device)
        if len(ids) == 0:
            return
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.torch_device)
        mask[ids] = True
        keep_cfrc = self._cfrc.clone()
        self._torch(self._reset_mask).copy_(mask)
        with self._device_work():
            mjw.reset_data(self.m, self.d, reset=self._reset_mask)
        q = torch.as_tensor(qpos, dtype=torch.float32, device=self.torch_device)
        self._qpos[ids] = q
        self._qvel[ids] = torch.as_tensor(qvel, dtype=torch.float32, device=self.torch_device)
        self._ctrl[ids] = q[:, self._joint_qpos]
        with self._device_work():
            mjw.forward(self.m, self.d)
        self._cfrc[~mask] = keep_cfrc[~mask]

    def set_root_wrench(self, wrench: np.ndarray) -> None:
        self._xfrc[:, 1] = torch.as_tensor(wrench, dtype=torch.float32,
                                           device=self.torch_device)

    def add_root_velocity(self, env_ids: np.ndarray, delta: np.ndarray) -> None:
        ids = torch.as_tensor(np.asarray(env_ids), dtype=torch.long, device=self.torch_device)
        self._qvel[ids, :6] += torch.as_tensor(delta, dtype=torch.float32,
                                               device=self.torch_device)

    def set_model_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        if not self.per_env_models:
            raise RuntimeError("model randomisation needs MujocoWarpBackend(per_env_models=True)")
        dev = self.torch_device
        ids = torch.as_tensor(np.asarray(env_ids), dtype=torch.long, device=dev)

        def f32(values: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(values, dtype=torch.float32, device=dev)

        field = {f: self._torch(getattr(self.m, f)) for f in RANDOMISED_FIELDS}
        base = self._base
        friction = base["geom_friction"][ids].clone()
        friction[..., 0] *= f32(params.friction_scale)[:, None]
        field["geom_friction"][ids] = friction
        mass = base["body_mass"][ids].clone()
        mass[:, 1:] *= f32(params.mass_scale)
        field["body_mass"][ids] = mass
        ipos = base["body_ipos"][ids].clone()
        ipos[:, 1:] += f32(params.com_offset)
        field["body_ipos"][ids] = ipos
        gain = base["actuator_gainprm"][ids].clone()
        gain[..., 0] *= f32(params.kp_scale)
        field["actuator_gainprm"][ids] = gain
        bias = base["actuator_biasprm"][ids].clone()
        bias[..., 1] *= f32(params.kp_scale)
        bias[..., 2] *= f32(params.kd_scale)
        field["actuator_biasprm"][ids] = bias

    # -- exact resume ----------------------------------------------------------------------
    _STATE_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied",
                     "xfrc_applied", "xpos", "xquat", "cvel", "subtree_com", "cfrc_ext")

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The integration state (with the solver's warm start) and the task-facing arrays:
        restoring both continues a run exactly."""
        state = {f: self._torch(getattr(self.d, f)).detach().cpu().clone()
                 for f in self._STATE_FIELDS}
        state["latency"] = self._latency.cpu().clone()
        return state

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for f in self._STATE_FIELDS:
            target = self._torch(getattr(self.d, f))
            if tuple(state[f].shape) != tuple(target.shape):
                raise ValueError(f"simulator state {f} of shape {tuple(state[f].shape)}, "
                                 f"expected {tuple(target.shape)}")
            target.copy_(state[f])  # in place: the task's views stay valid
        if "latency" in state:  # absent from a state saved before command latency existed
            self.set_command_latency(np.arange(self.num_envs), state["latency"].numpy())

    @property
    def qpos(self) -> np.ndarray:
        """(N, nq) positions as of the last step or reset (a copy, on the host)."""
        return self._qpos.detach().cpu().numpy()

    @property
    def state(self) -> SimState:
        return self.state_from(self.raw)

    def state_from(self, raw: tuple[torch.Tensor, ...]) -> SimState:
        """The task's view of Warp's arrays (world body dropped), torch maths only."""
        qpos, qvel, xpos, xquat, cvel, subtree_com, cfrc = raw
        pos, com = xpos[:, 1:], subtree_com[:, 1]
        ang = cvel[:, 1:, :3]
        lin = cvel[:, 1:, 3:] + torch.cross(ang, pos - com[:, None], dim=-1)
        return SimState(
            # The buffers' device (a no-op where they are): the task's maths can be
            # checked on another device than the one this backend steps.
            joint_pos=qpos[:, self._joint_qpos.to(qpos.device)],
            joint_vel=qvel[:, self._joint_qvel.to(qvel.device)],
            body_pos_w=pos,
            body_rot_w=quat_to_matrix(xquat[:, 1:]),
            body_lin_vel_w=lin,
            body_ang_vel_w=ang,
            com_w=com,
            contact_force=cfrc[:, 1:, 3:].norm(dim=-1),
        )

    def close(self) -> None:
        self._period_graph = None
