"""G1 robot variants, constants and MuJoCo kinematics helpers."""

from ams.robot.g1 import DEFAULT_ROBOT, LOCKED_IN_23DOF, VARIANTS
from ams.robot.model import Robot, load_robot

__all__ = ["DEFAULT_ROBOT", "LOCKED_IN_23DOF", "VARIANTS", "Robot", "load_robot"]
