"""One MuJoCo model holding the robot twice: the policy's robot and the reference as a
translucent ghost. Both come from the scene file the simulator loads, so the viewer and the
renderer draw exactly the meshes that training collides with and sees."""

from __future__ import annotations

import mujoco
import numpy as np

from ams.robot import Robot, load_robot

GHOST_PREFIX = "reference/"
GHOST_RGBA = (0.35, 0.65, 1.0, 0.35)


class GhostScene:
    """The robot and, with ``ghost``, its reference as a ghost in one model; ``pose`` sets
    both. Without a ghost the robot itself plays the reference."""

    def __init__(self, robot: Robot | str, ghost: bool = True):
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        spec = mujoco.MjSpec.from_file(str(self.robot.mjcf_path))
        for key in list(spec.keys):  # a keyframe sized for one robot, not for two
            spec.delete(key)
        if ghost:
            copy = mujoco.MjSpec.from_file(str(self.robot.mjcf_path))
            for key in list(copy.keys):
                copy.delete(key)
            for geom in copy.geoms:
                geom.rgba = GHOST_RGBA
                geom.material = ""
                geom.contype = geom.conaffinity = 0
            spec.worldbody.add_frame().attach_body(copy.worldbody.first_body(), GHOST_PREFIX,
                                                   "")
        self.ghost = ghost
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.nq = self.robot.model.nq

    def pose(self, robot_qpos: np.ndarray | None, ref_qpos: np.ndarray) -> mujoco.MjData:
        """Kinematics of both; a track without a rollout shows the reference on the robot
        (and the ghost, if any, in the same pose)."""
        self.data.qpos[:self.nq] = ref_qpos if robot_qpos is None else robot_qpos
        if self.ghost:
            self.data.qpos[self.nq:] = ref_qpos
        mujoco.mj_kinematics(self.model, self.data)
        return self.data
