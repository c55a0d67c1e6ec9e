"""Batched simulator backends behind one small interface (reset, set_targets, step, state)."""

from ams.robot import Robot
from ams.sim.backend import SimBackend, SimState
from ams.sim.mujoco_cpu import MujocoCpuBackend

__all__ = ["MujocoCpuBackend", "SimBackend", "SimState", "make_backend"]


def make_backend(kind: str, robot: Robot, num_envs: int, decimation: int,
                 per_env_models: bool, threads: int | None = None, device: str = "cpu"
                 ) -> SimBackend:
    """The simulator a run asked for: "cpu" (the C engine) or "warp" (MuJoCo Warp, on
    ``device``: "cpu" or "cuda[:k]")."""
    if kind == "warp":
        from ams.sim.mujoco_warp import MujocoWarpBackend, warp_available

        if not warp_available():
            from ams.errors import AmsError

            raise AmsError("backend warp needs mujoco-warp and warp-lang: "
                           "pip install -e '.[gpu]'")
        return MujocoWarpBackend(robot, num_envs, device=device, decimation=decimation,
                                 per_env_models=per_env_models)
    return MujocoCpuBackend(robot, num_envs, threads=threads, decimation=decimation,
                            per_env_models=per_env_models)
