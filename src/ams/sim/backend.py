"""What the tracking task needs from a simulator, whichever engine steps it.

The task logic is torch over batched state tensors; a backend only resets environments,
takes joint position targets, steps the physics and exposes the state. CPU MuJoCo is the
embedded default; a GPU backend (MuJoCo Warp) fits the same protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch


@dataclass
class SimState:
    """World-frame state of N robots; all bodies (pelvis first)."""

    joint_pos: torch.Tensor  # (N, J)
    joint_vel: torch.Tensor  # (N, J)
    body_pos_w: torch.Tensor  # (N, B, 3)
    body_rot_w: torch.Tensor  # (N, B, 3, 3) orientations
    body_lin_vel_w: torch.Tensor  # (N, B, 3) velocity of each body's frame origin
    body_ang_vel_w: torch.Tensor  # (N, B, 3)
    com_w: torch.Tensor  # (N, 3) whole-body centre of mass
    contact_force: torch.Tensor  # (N, B) norm of the contact force on each body


@dataclass
class ModelParams:
    """Per-environment physical parameters a domain randomiser may change."""

    friction_scale: np.ndarray  # (N,)
    mass_scale: np.ndarray  # (N, B)
    com_offset: np.ndarray  # (N, B, 3)
    kp_scale: np.ndarray  # (N, J)
    kd_scale: np.ndarray  # (N, J)


def check_latency(substeps: np.ndarray, decimation: int) -> np.ndarray:
    """Command latencies as integer substeps within one period (a later command is a
    whole policy step late: the randomiser's action delay)."""
    substeps = np.asarray(substeps, dtype=np.int64)
    if substeps.size and (substeps.min() < 0 or substeps.max() >= decimation):
        raise ValueError(f"command latency must be 0 to {decimation - 1} substeps, "
                         f"got {substeps.min()} to {substeps.max()}")
    return substeps


class SimBackend(Protocol):
    num_envs: int
    step_dt: float  # policy period: timestep × decimation

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put the given environments in (qpos, qvel) and refresh their state."""

    def set_targets(self, joint_targets: torch.Tensor) -> None:
        """Joint position targets (N, J) for the actuator PD of the next step."""

    def set_command_latency(self, env_ids: np.ndarray, substeps: np.ndarray) -> None:
        """A robot's command latency: from now on, in each period of the given
        environments the new targets act only after ``substeps`` physics substeps (0 to
        decimation − 1), the previous ones holding until then."""

    def step(self, alongside: Callable[[], object] | None = None) -> None:
        """Advance every environment by one policy period. ``alongside``: work for the
        calling thread while the physics runs (it must not touch the simulator's state):
        the CPU backend's other threads step robots meanwhile, a GPU's kernels run after
        their launch returns."""

    def set_root_wrench(self, wrench: np.ndarray) -> None:
        """World force and torque (N, 6) on the root body, held over the next steps."""

    def add_root_velocity(self, env_ids: np.ndarray, delta: np.ndarray) -> None:
        """Push: add (n, 6) [linear world, angular body] to the root velocity."""

    def set_model_params(self, env_ids: np.ndarray, params: ModelParams) -> None:
        """Apply randomised physical parameters to the given environments."""

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The complete simulator state (tensors), for an exact resume."""

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore ``state_dict``'s state; the buffers behind ``raw`` are updated in place."""

    # The backend's state buffers as tensors, fixed objects updated in place by ``step`` and
    # ``reset``; ``state_from`` turns them into a SimState with torch maths only, so that
    # the task's compiled step can read the simulator without leaving the graph.
    raw: tuple[torch.Tensor, ...]

    @property
    def qpos(self) -> np.ndarray:
        """(N, nq) MuJoCo positions as of the last step or reset: what evaluation records
        so that `ams view` can pose the robot's meshes."""

    def state_from(self, raw: tuple[torch.Tensor, ...]) -> SimState: ...

    @property
    def state(self) -> SimState: ...
