"""The student's observation from what a robot measures, in the ONNX file's layout: shared by
`ams play` (MuJoCo state) and `ams deploy` (LowState_ messages), so both feed the policy the
same vector the training code built (a test holds them equal)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ams.deploy.layout import future_steps, observes_base_state
from ams.deploy.policy_file import PolicyFile
from ams.errors import AmsError
from ams.motion.clip import Clip
from ams.motion.quat import wxyz_to_xyzw


def quat_matrices(quat_wxyz: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    flat = quat_wxyz.reshape(-1, 4)
    return Rotation.from_quat(wxyz_to_xyzw(flat)).as_matrix().reshape(*quat_wxyz.shape[:-1],
                                                                       3, 3)


def yaw_of(rot: np.ndarray) -> float:
    """Heading of a rotation matrix: the angle of its x axis in the floor plane."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def reference_terms(joint_pos: np.ndarray, ref_anchor_rot: np.ndarray, root_rot: np.ndarray,
                    root_lin_vel: np.ndarray, root_ang_vel: np.ndarray,
                    anchor_rot: np.ndarray) -> np.ndarray:
    """Joints, the reference anchor relative to the robot's (6D), the reference root's
    velocities in its own frame."""
    rel = anchor_rot.T @ ref_anchor_rot
    return np.concatenate([joint_pos, rel[:, :2].T.reshape(6), root_rot.T @ root_lin_vel,
                           root_rot.T @ root_ang_vel])


@dataclass
class Estimate:
    """What a state estimator adds to the IMU: the anchor body's world position and the
    pelvis's linear velocity in the pelvis frame (MuJoCo's exact values in ``ams play``)."""

    anchor_pos: np.ndarray
    base_lin_vel_b: np.ndarray


class Reference:
    """A clip as the student reads it, turned about the vertical by ``yaw`` (a robot starts
    facing wherever it stands; the student sees only the reference relative to itself, so
    turning the whole clip to the robot's heading changes nothing else). ``future_steps``:
    the look-ahead frames the policy reads (the clip's last frame past its end, as in
    training)."""

    def __init__(self, clip: Clip, anchor: int, yaw: float = 0.0,
                 future_steps: tuple[int, ...] = ()):
        turn = rotation_z(yaw)
        rot = quat_matrices(clip.body_quat_w)
        self.clip = clip
        self.joint_pos = clip.joint_pos
        self.anchor_rot = turn @ rot[:, anchor]
        self.anchor_pos = clip.body_pos_w[:, anchor] @ turn.T
        self.root_rot = rot[:, 0]  # velocities are read in the root's own frame: no turn
        self.root_lin_vel = clip.body_lin_vel_w[:, 0]
        self.root_ang_vel = clip.body_ang_vel_w[:, 0]
        self.future_steps = tuple(future_steps)

    @property
    def frames(self) -> int:
        return self.clip.frames

    def terms(self, frame: int, anchor_rot: np.ndarray) -> np.ndarray:
        """The current frame's terms, then the look-ahead's (all of them without a world
        position of the robot)."""
        now = reference_terms(self.joint_pos[frame], self.anchor_rot[frame],
                              self.root_rot[frame], self.root_lin_vel[frame],
                              self.root_ang_vel[frame], anchor_rot)
        if not self.future_steps:
            return now
        ahead = np.minimum(frame + np.array(self.future_steps), self.frames - 1)
        ref_rot = self.anchor_rot[frame]
        displaced = (self.anchor_pos[ahead] - self.anchor_pos[frame]) @ ref_rot
        rel = anchor_rot.T @ self.anchor_rot[ahead]  # (K, 3, 3)
        return np.concatenate([now, self.joint_pos[ahead].reshape(-1), displaced.reshape(-1),
                               rel[..., :2].transpose(0, 2, 1).reshape(-1)])

    def base_terms(self, frame: int, anchor_rot: np.ndarray, estimate: Estimate
                   ) -> np.ndarray:
        """The reference anchor in the robot's anchor frame, the pelvis's velocity."""
        return np.concatenate([anchor_rot.T @ (self.anchor_pos[frame] - estimate.anchor_pos),
                               estimate.base_lin_vel_b])


class StudentObservation:
    """Proprioception history (oldest first) followed by the reference terms."""

    def __init__(self, policy: PolicyFile):
        self.policy = policy
        self.history = np.zeros((policy.history, 0))
        self.future_steps = future_steps(policy.layout)
        self.base_state = observes_base_state(policy.layout)

    def proprioception(self, joint_pos: np.ndarray, joint_vel: np.ndarray,
                       pelvis_rot: np.ndarray, gyro: np.ndarray,
                       action: np.ndarray) -> np.ndarray:
        """Encoders, the pelvis IMU (angular velocity in its frame, gravity direction) and
        the last action."""
        return np.concatenate([joint_pos - self.policy.default_joint_pos, joint_vel, gyro,
                               -pelvis_rot[2, :], action])

    def start(self, prop: np.ndarray) -> None:
        self.history = np.tile(prop, (self.policy.history, 1))

    def push(self, prop: np.ndarray) -> None:
        self.history = np.concatenate([self.history[1:], prop[None]])

    def vector(self, reference: Reference, frame: int, anchor_rot: np.ndarray,
               estimate: Estimate | None = None) -> np.ndarray:
        """(1, D) float32, ready for the policy; ``estimate`` where its layout observes the
        base state."""
        terms = reference.terms(frame, anchor_rot)
        if self.base_state:
            if estimate is None:
                raise AmsError(f"{self.policy.path}: the policy observes the base position "
                               "and velocity (a state estimator's); none is given")
            terms = np.concatenate([terms, reference.base_terms(frame, anchor_rot, estimate)])
        return self.with_terms(terms)

    def with_terms(self, terms: np.ndarray) -> np.ndarray:
        """The history followed by reference terms (`reference_terms`), (1, D) float32."""
        return np.concatenate([self.history.reshape(-1), terms])[None].astype(np.float32)
