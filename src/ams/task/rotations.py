"""Batched rotation maths in torch. Rotations are 3×3 matrices on the hot path: a matmul is
one operation where a quaternion product is thirty small ones, and at laptop batch sizes the
per-operation overhead, not arithmetic, sets the speed. Quaternions are wxyz (MuJoCo's)."""

from __future__ import annotations

import torch


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q.shape[:-1], 3, 3)


def compose(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a·b for broadcast stacks of 3×3 matrices. Elementwise, not bmm: inductor fuses it
    into the surrounding loop, where a matmul is a separate library call per step."""
    return (a.unsqueeze(-1) * b.unsqueeze(-3)).sum(-2)


def compose_transposed(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a·bᵀ, elementwise like ``compose``."""
    return (a.unsqueeze(-2) * b.unsqueeze(-3)).sum(-1)


def transposed_compose(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """aᵀ·b, elementwise like ``compose``."""
    return (a.unsqueeze(-1) * b.unsqueeze(-2)).sum(-3)


def rotate(rot: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R·v, broadcasting rotations (…, 3, 3) over vectors (…, 3). Elementwise, not bmm:
    for 3×3 blocks a multiply and a sum are several times cheaper than a batched matmul."""
    return (rot * v.unsqueeze(-2)).sum(-1)


def rotate_inverse(rot: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rᵀ·v: a world vector in the rotated frame."""
    return (rot * v.unsqueeze(-1)).sum(-2)


def yaw_matrix(rot: torch.Tensor) -> torch.Tensor:
    """The heading-only part of rotations (about world z)."""
    yaw = torch.atan2(rot[..., 1, 0], rot[..., 0, 0])
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, -s, zero, s, c, zero, zero, zero, one], -1).reshape(
        *c.shape, 3, 3)


def angle_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle in [0, π] of the rotation taking ``b`` to ``a`` (atan2: exact near zero)."""
    e = compose_transposed(a, b)
    axis = torch.stack([e[..., 2, 1] - e[..., 1, 2], e[..., 0, 2] - e[..., 2, 0],
                        e[..., 1, 0] - e[..., 0, 1]], dim=-1)
    trace = e[..., 0, 0] + e[..., 1, 1] + e[..., 2, 2]
    return torch.atan2(0.5 * axis.norm(dim=-1), 0.5 * (trace - 1.0))


def matrix_6d(rot: torch.Tensor) -> torch.Tensor:
    """First two columns of the rotation matrix: a continuous rotation encoding."""
    return rot[..., :2].transpose(-1, -2).reshape(*rot.shape[:-2], 6)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def rotation_vector(rot: torch.Tensor) -> torch.Tensor:
    """Axis × angle (…, 3) of rotation matrices (…, 3, 3), for angles below π."""
    axis = torch.stack([rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0],
                        rot[..., 1, 0] - rot[..., 0, 1]], dim=-1)
    trace = rot[..., 0, 0] + rot[..., 1, 1] + rot[..., 2, 2]
    sin = 0.5 * axis.norm(dim=-1, keepdim=True)
    angle = torch.atan2(sin, 0.5 * (trace[..., None] - 1.0))
    return axis * (0.5 * angle / sin.clamp(min=1e-9))
