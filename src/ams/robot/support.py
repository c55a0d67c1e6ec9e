"""The physical sole: one support geometry, derived from the robot model.

The G1's foot touches the floor through the capsules and spheres of its foot collision
geoms. Their extent, radius included, in the foot body frame is the support rectangle of
one foot; with both feet down the support region is the convex hull of both rectangles.
The generator, its validation, the ``com_support`` reward, the metrics and the clip checks
all take the sole from here, so none of them can disagree about where the foot is.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from ams.robot.model import Robot

_FOOT_GEOM = re.compile(r"^(left|right)_foot\d+_collision$")


@dataclass(frozen=True)
class Sole:
    """A foot's support rectangle in its body frame (x forward, y left), metres."""

    centre: np.ndarray  # (3,) rectangle centre in the foot body frame (z: the sole's height)
    half_size: np.ndarray  # (2,) half extents along the foot's x and y


_CACHE: dict[int, Sole] = {}


def sole(robot: Robot) -> Sole:
    """The sole rectangle of a foot (both feet share it: the right one is mirrored)."""
    key = id(robot.model)
    if key not in _CACHE:
        _CACHE[key] = _measure(robot)
    return _CACHE[key]


def _measure(robot: Robot) -> Sole:
    model = robot.model
    points = []
    for foot in robot.foot_bodies:
        body = model.body(foot).id
        side = -1.0 if foot.startswith("right") else 1.0
        for g in range(model.ngeom):
            name = model.geom(g).name
            if model.geom_bodyid[g] != body or not _FOOT_GEOM.match(name):
                continue
            radius = model.geom_size[g, 0]
            centre = model.geom_pos[g]
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            axis = rot.reshape(3, 3)[:, 2]
            half = model.geom_size[g, 1] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE \
                else 0.0
            for end in (centre + half * axis, centre - half * axis):
                for dx, dy in ((radius, 0.0), (-radius, 0.0), (0.0, radius), (0.0, -radius)):
                    # Mirror the right foot's y so both feet give one symmetric rectangle.
                    points.append((end[0] + dx, side * (end[1] + dy), end[2] - radius))
    if not points:
        raise ValueError(f"{robot.name}: no foot collision geoms named like left_foot1_collision")
    pts = np.array(points)
    low, high = pts.min(0), pts.max(0)
    half_y = max(abs(low[1]), abs(high[1]))
    return Sole(centre=np.array([(low[0] + high[0]) / 2, 0.0, low[2]]),
                half_size=np.array([(high[0] - low[0]) / 2, half_y]))


def sole_corners(sole_pos: torch.Tensor, foot_rot: torch.Tensor, half: torch.Tensor
                 ) -> torch.Tensor:
    """(…, 4, 2) floor-plane corners of soles centred at ``sole_pos`` (…, 3) with foot
    rotations ``foot_rot`` (…, 3, 3) and half-size ``half`` (2,), counter-clockwise."""
    signs = torch.tensor([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]],
                         dtype=sole_pos.dtype, device=sole_pos.device)
    offsets = signs * half.to(sole_pos.dtype)  # (4, 2) in the foot frame
    axes = foot_rot[..., :2, :2]  # world xy of the foot's x and y axes (columns)
    return sole_pos[..., None, :2] + torch.einsum("...ij,kj->...ki", axes, offsets)


_PAIRS = torch.combinations(torch.arange(8), 2)  # candidate hull edges among 8 corners


def support_polygon_distance(point: torch.Tensor, corners: torch.Tensor,
                             support: torch.Tensor) -> torch.Tensor:
    """Distance (N,) of floor points (N, 2) to the convex hull of the soles (N, 2, 4, 2)
    of the feet in ``support`` (N, 2) bool; 0 inside. Rows without support get the
    distance to both soles' hull (callers mask them). Fixed shapes: it compiles.

    The hull's edges are the corner pairs with every corner on one side; the point is
    inside when no such edge has it on the other side, else the nearest edge gives the
    distance."""
    own = support[:, :, None, None]
    corners = torch.where(own | ~support.any(1)[:, None, None, None], corners,
                          corners.flip(1))  # a lifted foot's slot repeats the other sole
    pts = corners.reshape(corners.shape[0], 8, 2)
    pairs = _PAIRS.to(pts.device)
    a, b = pts[:, pairs[:, 0]], pts[:, pairs[:, 1]]  # (N, P, 2)
    edge = b - a
    rel = pts[:, None] - a[:, :, None]  # (N, P, 8, 2)
    cross = edge[..., None, 0] * rel[..., 1] - edge[..., None, 1] * rel[..., 0]
    scale = edge.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    cross = cross / scale  # signed distances of the corners from each edge's line
    tol = 1e-7
    left, right = (cross >= -tol).all(-1), (cross <= tol).all(-1)
    hull = (left | right) & (scale[..., 0] > 1e-7)
    to_point = point[:, None] - a
    side = (edge[..., 0] * to_point[..., 1] - edge[..., 1] * to_point[..., 0]) / scale[..., 0]
    beyond = hull & ((left & (side < -tol)) | (right & ~left & (side > tol)))
    t = ((to_point * edge).sum(-1) / scale[..., 0].pow(2)).clamp(0.0, 1.0)
    gap = (to_point - t[..., None] * edge).norm(dim=-1)
    nearest = torch.where(hull, gap, torch.full_like(gap, 1e9)).min(-1).values
    return torch.where(beyond.any(-1), nearest, torch.zeros_like(nearest))


def _world_corners(robot: Robot, foot_pos: np.ndarray, foot_mat: np.ndarray) -> torch.Tensor:
    """(…, 4, 2) corners of the robot's soles from foot body poses (…, 3), (…, 3, 3)."""
    s = sole(robot)
    rot = torch.as_tensor(foot_mat, dtype=torch.float64)
    centre = torch.as_tensor(foot_pos, dtype=torch.float64) + rot @ torch.as_tensor(s.centre)
    return sole_corners(centre, rot, torch.as_tensor(s.half_size))


def support_distance(robot: Robot, point_xy: np.ndarray, foot_pos: np.ndarray,
                     foot_mat: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Per frame, the distance (T,) of a floor point (T, 2) to the hull of the soles of the
    feet in ``support`` (T, 2) bool, from foot body poses (T, 2, 3) and rotation matrices
    (T, 2, 3, 3); NaN where no foot supports. The same code as the ``com_support`` reward."""
    mask = torch.as_tensor(np.asarray(support, dtype=bool))
    d = support_polygon_distance(torch.as_tensor(point_xy, dtype=torch.float64),
                                 _world_corners(robot, foot_pos, foot_mat), mask)
    return np.where(mask.any(1).numpy(), d.numpy(), np.nan)


def sole_corners_world(robot: Robot, foot_pos: np.ndarray, foot_mat: np.ndarray) -> np.ndarray:
    """(…, 4, 2) corners of one robot's soles from foot body poses, numpy in and out."""
    return _world_corners(robot, foot_pos, foot_mat).numpy()
