"""Batched simulator backends behind one small interface (reset, set_targets, step, state)."""

from ams.sim.backend import SimBackend, SimState
from ams.sim.mujoco_cpu import MujocoCpuBackend

__all__ = ["MujocoCpuBackend", "SimBackend", "SimState"]
