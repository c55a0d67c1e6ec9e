"""Teacher (privileged) and student (deployable) observations.

The student sees only what a real G1 measures (joint encoders, IMU angular velocity and
gravity direction, its own last action) plus the reference expressed relative to the
robot, optionally the clip's next frames; world positions and the root's linear velocity
only where the config says a state estimator gives them (`student_base_state`), so by
default it is invariant to where the robot stands on the floor. The teacher also sees the
root velocity, all body poses, contact forces, the episode's randomisation and future
reference frames.
"""

from __future__ import annotations

import torch

from ams.task.context import StepContext, in_frame
from ams.task.rotations import matrix_6d, rotate_inverse, transposed_compose


def proprioception(ctx: StepContext, default_joint_pos: torch.Tensor) -> torch.Tensor:
    """One step of what the robot's own sensors give: (N, 3J + 6)."""
    root = ctx.root_rot
    return torch.cat([
        ctx.state.joint_pos - default_joint_pos,
        ctx.state.joint_vel,
        rotate_inverse(root, ctx.state.body_ang_vel_w[:, 0]),
        -root[:, 2, :],  # gravity direction in the pelvis (IMU) frame
        ctx.actions,
    ], dim=-1)


def reference_relative(ctx: StepContext) -> torch.Tensor:
    """The reference as a real robot can use it: joints, the reference anchor's orientation
    relative to the robot's anchor, the reference root's velocities in its own frame."""
    rel = transposed_compose(ctx.anchor_rot, ctx.ref_anchor_rot)
    ref_root = ctx.ref.body_rot_w[:, 0]
    return torch.cat([
        ctx.ref.joint_pos,
        matrix_6d(rel),
        rotate_inverse(ref_root, ctx.ref.body_lin_vel_w[:, 0]),
        rotate_inverse(ref_root, ctx.ref.body_ang_vel_w[:, 0]),
    ], dim=-1)


def student_future(ctx: StepContext, future_joint_pos: torch.Tensor,
                   future_anchor_pos: torch.Tensor, future_anchor_rot: torch.Tensor
                   ) -> torch.Tensor:
    """The clip's next frames as a robot can use them: (N, K·(J + 9)) — each frame's joints,
    then each anchor position in the current reference anchor's frame (the clip's own
    displacement, no world position of the robot), then each anchor orientation relative to
    the robot's anchor (6D), as the current frame's term."""
    n = future_joint_pos.shape[0]
    ahead = rotate_inverse(ctx.ref_anchor_rot[:, None],
                           future_anchor_pos - ctx.ref_anchor_pos[:, None])
    rel = transposed_compose(ctx.anchor_rot[:, None], future_anchor_rot)
    return torch.cat([future_joint_pos.reshape(n, -1), ahead.reshape(n, -1),
                      matrix_6d(rel).reshape(n, -1)], dim=-1)


def base_state(ctx: StepContext) -> torch.Tensor:
    """What a state estimator gives: the reference anchor in the robot's anchor frame and
    the pelvis's linear velocity in its own frame, (N, 6)."""
    return torch.cat([rotate_inverse(ctx.anchor_rot, ctx.ref_anchor_pos - ctx.anchor_pos),
                      rotate_inverse(ctx.root_rot, ctx.state.body_lin_vel_w[:, 0])], dim=-1)


def student_size(num_joints: int, history: int, num_future: int = 0,
                 base_state: bool = False) -> int:
    return (history * (3 * num_joints + 6) + num_joints + 12 + num_future * (num_joints + 9)
            + (6 if base_state else 0))


def teacher(ctx: StepContext, default_joint_pos: torch.Tensor, future_joint_pos: torch.Tensor,
            future_anchor_pos: torch.Tensor, future_anchor_rot: torch.Tensor,
            randomization: torch.Tensor, weight_n: float) -> torch.Tensor:
    """Everything the simulator knows that helps tracking."""
    n = ctx.anchor_pos.shape[0]
    anchor_pos, anchor_rot = ctx.anchor_pos, ctx.anchor_rot
    ref_anchor_b, ref_anchor_q = in_frame(ctx.ref_anchor_pos[:, None],
                                          ctx.ref_anchor_rot[:, None], anchor_pos, anchor_rot)
    fut_pos_b, fut_quat_b = in_frame(future_anchor_pos, future_anchor_rot, anchor_pos,
                                     anchor_rot)
    body_b, body_q = in_frame(ctx.body_pos, ctx.body_rot, anchor_pos, anchor_rot)
    ref_b, ref_q = in_frame(ctx.ref_body_pos_rel, ctx.ref_body_rot_rel, anchor_pos,
                            anchor_rot)
    feet_force = ctx.state.contact_force[:, ctx.feet] / weight_n
    return torch.cat([
        proprioception(ctx, default_joint_pos),
        ctx.ref.joint_pos, ctx.ref.joint_vel,
        ref_anchor_b.reshape(n, -1), matrix_6d(ref_anchor_q).reshape(n, -1),
        future_joint_pos.reshape(n, -1), fut_pos_b.reshape(n, -1),
        matrix_6d(fut_quat_b).reshape(n, -1),
        rotate_inverse(ctx.root_rot, ctx.state.body_lin_vel_w[:, 0]),
        body_b.reshape(n, -1), matrix_6d(body_q).reshape(n, -1),
        ref_b.reshape(n, -1), matrix_6d(ref_q).reshape(n, -1),
        feet_force, randomization,
    ], dim=-1)


def teacher_size(num_joints: int, num_bodies: int, num_future: int, num_random: int) -> int:
    return ((3 * num_joints + 6) + 2 * num_joints + 9 + num_future * (num_joints + 9) + 3
            + 2 * 9 * num_bodies + 2 + num_random)


def teacher_noise_widths(num_joints: int, num_bodies: int, num_future: int,
                         num_random: int) -> torch.Tensor:
    """One uniform-noise half-width per entry of ``teacher``'s vector: the widths of what a
    robot measures (deploy/layout.py MEASUREMENT_NOISE) on its proprioception, the
    reference anchor's pose relative to the robot (now and ahead) and the root velocity;
    none on what comes from the clip alone or only from the simulator (body poses,
    contact forces, the randomisation)."""
    from ams.deploy.layout import MEASUREMENT_NOISE as w

    def block(width: float, size: int) -> list[float]:
        return [width] * size

    j, k = num_joints, num_future
    widths = (block(w["joint_pos_rel"], j) + block(w["joint_vel"], j)
              + block(w["base_ang_vel"], 3) + block(w["projected_gravity"], 3) + block(0.0, j)
              + block(0.0, 2 * j) + block(w["ref_anchor_pos_b"], 3)
              + block(w["ref_anchor_ori_6d"], 6) + block(0.0, k * j)
              + block(w["ref_anchor_pos_b"], 3 * k) + block(w["ref_future_anchor_ori_6d"], 6 * k)
              + block(w["base_lin_vel"], 3)
              + block(0.0, 2 * 9 * num_bodies + 2 + num_random))
    return torch.tensor(widths)
