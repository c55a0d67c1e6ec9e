"""Left-right mirror symmetry of the tracking task, for rsl-rl's symmetry extension.

The mirror about the robot's sagittal plane (y → −y) maps a state to another the robot
can be in, and a clip to the clip of the other side. Every observation term is a list of
items (joints, bodies, feet, single vectors) expressed in a frame whose x-z plane is the
sagittal plane, so its mirror image is a permutation of the items (left ↔ right twins) and
a sign per element: a position or linear velocity (x, y, z) → (x, −y, z), an angular
velocity (an axial vector) → (−x, y, −z), a rotation matrix R → M R M with M = diag(1, −1, 1),
a joint angle → ± its twin's (``ams.robot.g1.mirror_joint_sign``). So one index and one sign
vector per observation group mirror it; actions are joint offsets and mirror as joints.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ams.errors import AmsError
from ams.motion import quat
from ams.motion.clip import Clip, clip_from_joints
from ams.motion.library import Library
from ams.robot import Robot
from ams.robot.g1 import mirror_joint_sign, mirror_permutation

MIRRORED_SUFFIX = "_mirrored"
VECTOR = (1.0, -1.0, 1.0)
AXIAL = (-1.0, 1.0, -1.0)
SCALAR = (1.0,)
# matrix_6d keeps the first two columns (R00, R10, R20, R01, R11, R21); M R M flips R_ij
# by m_i·m_j.
ROTATION_6D = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)


class Layout:
    """Builds the (index, sign) of a concatenated observation, term by term in order."""

    def __init__(self) -> None:
        self.index: list[int] = []
        self.sign: list[float] = []

    def add(self, perm: list[int], signs: np.ndarray | tuple[float, ...]) -> Layout:
        """A term of ``len(perm)`` items; item k's mirror is item perm[k] times ``signs``
        (one row per item, or one row for all)."""
        signs = np.broadcast_to(np.asarray(signs, dtype=np.float64),
                                (len(perm), np.shape(signs)[-1]))
        width = signs.shape[1]
        offset = len(self.index)
        for k, source in enumerate(perm):
            self.index += [offset + source * width + e for e in range(width)]
            self.sign += signs[k].tolist()
        return self

    def repeat(self, count: int, term) -> Layout:
        for _ in range(count):
            term(self)
        return self

    def build(self) -> tuple[torch.Tensor, torch.Tensor]:
        return (torch.tensor(self.index, dtype=torch.long),
                torch.tensor(self.sign, dtype=torch.float32))


class TaskMirror:
    """The mirror of the tracking task's observations (teacher, student) and actions."""

    def __init__(self, robot: Robot, bodies: list[str], num_future: int, history: int,
                 student_future: int = 0, student_base_state: bool = False):
        joints = robot.joint_names
        self.joint_perm = mirror_permutation(joints)
        self.joint_sign = np.array([[mirror_joint_sign(j)] for j in joints])
        self.body_perm = mirror_permutation(bodies)
        one = [0]

        def joint_term(layout: Layout) -> Layout:
            return layout.add(self.joint_perm, self.joint_sign)

        def proprioception(layout: Layout) -> Layout:
            joint_term(joint_term(layout))  # joint positions, velocities
            layout.add(one, AXIAL).add(one, VECTOR)  # pelvis angular velocity, gravity
            return joint_term(layout)  # last actions

        bodies_perm = self.body_perm
        teacher = proprioception(Layout())
        joint_term(joint_term(teacher))  # reference joint positions and velocities
        teacher.add(one, VECTOR).add(one, ROTATION_6D)  # reference anchor in the anchor frame
        teacher.repeat(num_future, joint_term)
        teacher.add(list(range(num_future)), VECTOR).add(list(range(num_future)), ROTATION_6D)
        teacher.add(one, VECTOR)  # root linear velocity
        teacher.add(bodies_perm, VECTOR).add(bodies_perm, ROTATION_6D)  # bodies
        teacher.add(bodies_perm, VECTOR).add(bodies_perm, ROTATION_6D)  # reference bodies
        teacher.add(mirror_permutation(robot.foot_bodies), SCALAR)  # foot contact forces
        # Randomisation: friction, mass scale, torso CoM offset, kp, kd, delay, joint offsets.
        teacher.add([0, 1], SCALAR).add(one, VECTOR).add([0, 1, 2], SCALAR)
        joint_term(teacher)
        student = Layout().repeat(history, proprioception)
        joint_term(student).add(one, ROTATION_6D).add(one, VECTOR).add(one, AXIAL)
        ahead = list(range(student_future))
        student.repeat(student_future, joint_term).add(ahead, VECTOR).add(ahead, ROTATION_6D)
        if student_base_state:  # reference anchor in the anchor frame, pelvis velocity
            student.add(one, VECTOR).add(one, VECTOR)
        self.groups = {"teacher": teacher.build(), "student": student.build()}
        self.action = Layout().add(self.joint_perm, self.joint_sign).build()

    def observation(self, group: str, obs: torch.Tensor) -> torch.Tensor:
        index, sign = self.groups[group]
        if obs.shape[-1] != len(index):
            raise ValueError(f"{group} observation of size {obs.shape[-1]}, the mirror "
                             f"expects {len(index)}")
        return obs[..., index.to(obs.device)] * sign.to(obs.device)

    def actions(self, actions: torch.Tensor) -> torch.Tensor:
        index, sign = self.action
        return actions[..., index.to(actions.device)] * sign.to(actions.device)


def augment(env: Any, obs: Any = None, actions: torch.Tensor | None = None
            ) -> tuple[Any, torch.Tensor | None]:
    """rsl-rl's data-augmentation function: the batch followed by its mirror image.
    ``env`` is the RslEnv, whose ``mirror`` is the task's TaskMirror."""
    mirror: TaskMirror = env.mirror
    obs_out = actions_out = None
    if obs is not None:
        mirrored = obs.clone()
        for group in tuple(obs.keys()):  # iterating a TensorDict walks its batch
            mirrored[group] = mirror.observation(group, obs[group])
        obs_out = torch.cat([obs, mirrored], dim=0)
    if actions is not None:
        actions_out = torch.cat([actions, mirror.actions(actions)], dim=0)
    return obs_out, actions_out


def mirror_clip(clip: Clip, robot: Robot) -> Clip:
    """The same motion performed by the other side: root y and the roll/yaw of every
    rotation flip, left and right joints swap, and so do the feet's contact labels."""
    perm = mirror_permutation(robot.joint_names)
    signs = np.array([mirror_joint_sign(j) for j in robot.joint_names])
    root = clip.root_pos * np.array(VECTOR)
    # M R M for a quaternion (w, x, y, z): the axial vector part mirrors as (−x, y, −z).
    root_quat = quat.normalize(clip.root_quat * np.array([1.0, -1.0, 1.0, -1.0]))
    joints = clip.joint_pos[:, perm] * signs
    contacts = clip.contacts[:, ::-1]  # [left, right]
    support = {"left": "right", "right": "left"}.get(clip.support_foot or "")
    return clip_from_joints(robot, name=clip.name + MIRRORED_SUFFIX, fps=clip.fps, root_pos=root,
                            root_quat=root_quat, joint_pos=joints, source=clip.source,
                            support_foot=support, contacts=contacts)


def mirror_library(library: Library, split: str = "train") -> tuple[int, int]:
    """Add the mirror image of every clip of ``split`` (verified first, and each twin
    passing ``ams motion check``) to ``library``; returns (twins, twins written)."""
    from ams.motion.validate import check_clip
    from ams.robot import load_robot

    names = [n for n, e in library.entries.items() if e.split == split
             and not n.endswith(MIRRORED_SUFFIX)]
    if not names:
        raise AmsError(f"{library.root}: no clips to mirror in split {split!r}")
    twins = []
    for name in names:
        clip, problems = library.checked_clip(library.entries[name])
        if clip is None:
            raise AmsError(f"{library.root}: clip {name!r}: {problems[0]}")
        twin = mirror_clip(clip, load_robot(clip.robot))
        problems = check_clip(twin)
        if problems:
            raise AmsError(f"{library.root}: clip {name!r}: {problems[0]}")
        twins.append(twin)
    changed = sum(library.add(twin, split)[1] for twin in twins)
    library.save()
    return len(twins), changed
