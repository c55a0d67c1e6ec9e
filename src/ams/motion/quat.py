"""Quaternion helpers on numpy arrays, wxyz order (MuJoCo's), batched over leading axes."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def normalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions lie in the same hemisphere."""
    dots = np.sum(q[1:] * q[:-1], axis=-1, keepdims=True)
    signs = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    return np.concatenate([q[:1], q[1:] * signs], axis=0)


def angular_velocity(q: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity (T, ..., 3) of a quaternion track (T, ..., 4).

    Central differences inside, one-sided at the ends, like ``np.gradient`` for positions.
    """
    frames = q.shape[0]
    if frames < 2:
        return np.zeros(q.shape[:-1] + (3,))
    shape = q.shape[:-1]
    rot = Rotation.from_quat(wxyz_to_xyzw(q).reshape(-1, 4)).as_matrix().reshape(*shape, 3, 3)

    def omega(r_a: np.ndarray, r_b: np.ndarray, span: float) -> np.ndarray:
        delta = np.einsum("...ij,...kj->...ik", r_b, r_a)  # r_b · r_aᵀ, world frame
        return Rotation.from_matrix(delta.reshape(-1, 3, 3)).as_rotvec().reshape(
            *delta.shape[:-2], 3) / span

    out = np.empty(shape + (3,))
    out[0] = omega(rot[0], rot[1], dt)
    out[-1] = omega(rot[-2], rot[-1], dt)
    if frames > 2:
        out[1:-1] = omega(rot[:-2], rot[2:], 2 * dt)
    return out


def slerp(times: np.ndarray, q: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """Spherical interpolation of one quaternion track (T, 4) at ``new_times``."""
    interp = Slerp(times, Rotation.from_quat(wxyz_to_xyzw(q)))
    return xyzw_to_wxyz(interp(np.clip(new_times, times[0], times[-1])).as_quat())
