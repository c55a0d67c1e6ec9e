"""A dynamics filter for retargeted clips: the smallest horizontal shift of the body that
puts the centre of pressure the motion needs back inside the soles it stands on.

Retargeting copies the human's joint angles onto a body with other masses, and the
low-pass leaves accelerations that a person absorbs but the G1 cannot: by the inverse
dynamics of `ams.robot.dynamics`, the pieces of CMU 01_03 need their CoP more than 5 cm
outside the labelled soles in 14-53 % of their frames (Boxing_Toes 32-72 %), while the
synthetic clips of Algorithm 1 need 0 %. A policy then has to leave the reference in every
such frame, where the reward pays it to stay on it.

Filter (the cart-table model of a ZMP dynamics filter): shifting the pelvis by δ(t) in the
floor plane with the feet held where they are moves the CoM by ≈ α·δ and the CoP by
Δp ≈ α·(δ − (z_c/g)·δ̈). Each pass measures the CoP by inverse dynamics, asks every
supported frame whose CoP lies outside its soles (those labelled down or on the floor) for
the nearest point a margin inside, and solves one banded least-squares problem per axis for
the shift: those targets, frames already inside kept there (weakly), flights unaccelerated
(a uniform drift keeps a flight ballistic), small shifts. The legs are re-solved so that
both feet keep their poses, the next pass measures again, and the pass with the smallest
mean excursion is kept (the unfiltered motion if none improves on it). Only the pelvis's
horizontal position and the leg joints change; arms and head move with the pelvis.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.sparse import diags, vstack
from scipy.sparse.linalg import spsolve

from ams.robot.dynamics import EXCURSION_LEVELS_M, GRAVITY, ground_wrench
from ams.robot.floor import FLOOR_TOLERANCE_M
from ams.robot.model import Robot
from ams.robot.support import sole, sole_corners_world, support_distance

LEG_JOINT_WORDS = ("hip", "knee", "ankle")
LEG_DAMPING = 1e-3  # Levenberg damping of the leg solve (straight knees are singular)
LEG_STEP_RAD = 0.1  # largest joint change per Gauss-Newton step
REPORT_LEVEL_M = EXCURSION_LEVELS_M[1]  # the report's excursion level (5 cm)


@dataclass(frozen=True)
class BalanceFilterConfig:
    """Weights and limits of the filter; lengths in metres."""

    passes: int = 4
    max_shift_m: float = 0.10  # the filtered pelvis stays this close to the retargeted one
    max_goal_m: float = 0.2  # a CoP target further out is taken this far (nearly airborne)
    margin_m: float = 0.01  # the CoP target lies this far inside the support hull
    com_share: float = 0.85  # α: the CoM's shift per unit pelvis shift, feet held
    w_cop: float = 1.0  # per metre of CoP left outside the soles
    w_keep: float = 0.1  # per metre of CoP moved on a frame already inside
    w_shift: float = 0.3  # per metre of shift from the retargeted motion
    w_flight: float = 0.05  # per m/s² of shift acceleration during a flight
    leg_iterations: int = 8


@dataclass
class BalanceFilterReport:
    """Before/after of one clip: the share of its frames whose CoP lies over REPORT_LEVEL_M
    (5 cm) outside the soles the filter counts as support (labelled down or on the floor),
    the largest pelvis shift and the largest foot displacement it made."""

    outside_5cm_before: float
    outside_5cm_after: float
    max_shift_m: float
    max_foot_error_m: float

    def to_json(self) -> dict:
        return {k: round(float(v), 4) for k, v in self.__dict__.items()}


def balance_filter(robot: Robot, qpos: np.ndarray, contacts: np.ndarray, fps: float,
                   cfg: BalanceFilterConfig | None = None
                   ) -> tuple[np.ndarray, BalanceFilterReport]:
    """The filtered (T, nq) motion of ``qpos`` (T, nq) with feet ``contacts`` (T, 2)."""
    cfg = cfg or BalanceFilterConfig()
    contacts = np.asarray(contacts, dtype=bool)
    feet = [robot.model.body(b).id for b in robot.foot_bodies]
    legs = np.array([i for i, name in enumerate(robot.joint_names)
                     if any(word in name for word in LEG_JOINT_WORDS)])
    unfiltered = feet_and_com(robot, qpos)
    target_feet = unfiltered[:2]
    # A foot can push wherever its sole is on the floor, whatever the human labels said.
    contacts = contacts | (_sole_heights(robot, *target_feet) < FLOOR_TOLERANCE_M)
    out = qpos.copy()
    shift = np.zeros((len(qpos), 2))
    best, best_score, before = out, np.inf, None
    for k in range(cfg.passes + 1):
        # One kinematics pass feeds every measure below (pass 0 is the unfiltered motion).
        pos, mat, com_z = unfiltered if k == 0 else feet_and_com(robot, out)
        wrench = ground_wrench(robot, out, fps)
        cop, airborne = np.nan_to_num(wrench.cop), wrench.airborne
        supported = ~airborne & contacts.any(1)
        outside = np.where(supported, np.nan_to_num(
            support_distance(robot, cop, pos, mat, contacts)), 0.0)
        score = float(np.mean(outside))  # the mean excursion: the pass to keep
        share = float(np.mean(supported & (outside > REPORT_LEVEL_M)))
        if before is None:
            before = share
        if score < best_score:
            best, best_score, best_outside, best_feet = out, score, share, pos
        if k == cfg.passes:
            break
        goal = _cop_goal(robot, pos, mat, cop, contacts, supported, cfg.margin_m)
        goal *= np.minimum(1.0, cfg.max_goal_m / np.maximum(
            np.linalg.norm(goal, axis=1, keepdims=True), 1e-12))
        step = _solve_shift(goal, supported, outside > 0, airborne, shift, com_z, fps, cfg)
        shift = np.clip(shift + step, -cfg.max_shift_m, cfg.max_shift_m)
        out = qpos.copy()
        out[:, :2] += shift
        out = hold_feet(robot, out, target_feet, feet, legs, cfg.leg_iterations)
    foot_error = np.linalg.norm(best_feet - target_feet[0], axis=-1).max()
    moved = np.linalg.norm(best[:, :2] - qpos[:, :2], axis=1).max()
    return best, BalanceFilterReport(before or 0.0, best_outside, float(moved),
                                     float(foot_error))


def feet_and_com(robot: Robot, qpos: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot body positions (T, 2, 3) and rotations (T, 2, 3, 3), from the model the leg
    solve moves (the same frames it holds), and the whole-body CoM height (T,)."""
    model, data = robot.model, mujoco.MjData(robot.model)
    feet = [robot.model.body(b).id for b in robot.foot_bodies]
    pos, mat = np.empty((len(qpos), 2, 3)), np.empty((len(qpos), 2, 3, 3))
    com_z = np.empty(len(qpos))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        pos[t], mat[t] = data.xpos[feet], data.xmat[feet].reshape(2, 3, 3)
        com_z[t] = data.subtree_com[0, 2]
    return pos, mat, com_z


def _sole_heights(robot: Robot, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """(T, 2) height of each sole's centre above the floor."""
    return pos[..., 2] + (mat @ sole(robot).centre)[..., 2]


def _cop_goal(robot: Robot, pos: np.ndarray, mat: np.ndarray, cop: np.ndarray,
              contacts: np.ndarray, supported: np.ndarray, margin: float) -> np.ndarray:
    """Per frame, the CoP change (T, 2) that brings it ``margin`` inside the soles in
    contact (0 where it is inside already or nothing supports), for feet at ``pos``,
    ``mat``."""
    corners = sole_corners_world(robot, pos, mat)  # (T, 2, 4, 2)
    goal = np.zeros_like(cop)
    for t in np.flatnonzero(supported):
        points = corners[t][contacts[t]].reshape(-1, 2)
        goal[t] = _into_polygon(cop[t], points, margin) - cop[t]
    return goal


def _into_polygon(point: np.ndarray, points: np.ndarray, margin: float) -> np.ndarray:
    """``point`` if it lies ``margin`` inside the convex hull of ``points``, else the
    nearest point of that hull moved ``margin`` towards the hull's centre."""
    centre = points.mean(0)
    best, best_gap, inside = point, np.inf, True
    n = len(points)
    for i in range(n):
        for j in range(i + 1, n):
            a, b = points[i], points[j]
            edge = b - a
            cross = edge[0] * (points[:, 1] - a[1]) - edge[1] * (points[:, 0] - a[0])
            if not ((cross >= -1e-9).all() or (cross <= 1e-9).all()):
                continue  # not a hull edge
            length = np.linalg.norm(edge)
            if length < 1e-9:
                continue
            side = (edge[0] * (point[1] - a[1]) - edge[1] * (point[0] - a[0])) / length
            inner = np.sign(edge[0] * (centre[1] - a[1]) - edge[1] * (centre[0] - a[0]))
            if side * inner < margin:
                inside = False
            s = np.clip(np.dot(point - a, edge) / length**2, 0.0, 1.0)
            nearest = a + s * edge
            gap = float(np.linalg.norm(point - nearest))
            if gap < best_gap:
                best, best_gap = nearest, gap
    if inside:
        return point
    towards = centre - best
    norm = np.linalg.norm(towards)
    return best + (margin * towards / norm if norm > margin else towards)


def _solve_shift(goal: np.ndarray, supported: np.ndarray, outside: np.ndarray,
                 airborne: np.ndarray, shift: np.ndarray, com_z: np.ndarray, fps: float,
                 cfg: BalanceFilterConfig) -> np.ndarray:
    """The increment (T, 2) of the pelvis shift, one banded least-squares per axis."""
    frames = len(goal)
    if frames < 3:
        return np.zeros_like(goal)
    second = diags([np.ones(frames - 2), -2 * np.ones(frames - 2), np.ones(frames - 2)],
                   [0, 1, 2], shape=(frames - 2, frames)) * fps**2
    height = np.zeros(frames)
    height[1:-1] = com_z[1:-1] / GRAVITY
    # CoP change of each frame: α(δ − h·δ̈); the end frames have no δ̈ row.
    cop_map = cfg.com_share * (diags(np.ones(frames)) - diags(height)
                               @ vstack([np.zeros((1, frames)), second,
                                         np.zeros((1, frames))]).tocsr())
    weight = np.where(outside, cfg.w_cop, np.where(supported, cfg.w_keep, 0.0))
    weight[[0, -1]] = 0.0  # no δ̈ there: a CoP row would ask for the whole shift at once
    flight = np.zeros(frames)
    flight[1:-1] = airborne[1:-1]
    blocks = [diags(weight) @ cop_map, diags(cfg.w_flight * flight[1:-1]) @ second,
              cfg.w_shift * diags(np.ones(frames))]
    system = vstack(blocks).tocsc()
    normal = (system.T @ system).tocsc()
    step = np.zeros_like(goal)
    for axis in range(2):
        rhs = np.concatenate([weight * goal[:, axis], np.zeros(frames - 2),
                              -cfg.w_shift * shift[:, axis]])
        step[:, axis] = spsolve(normal, system.T @ rhs)
    return step


def hold_feet(robot: Robot, qpos: np.ndarray, target: tuple[np.ndarray, np.ndarray],
              feet: list[int], legs: np.ndarray, iterations: int) -> np.ndarray:
    """Re-solve the leg joints so that each foot body keeps its pose ``target``
    ((T, 2, 3) positions, (T, 2, 3, 3) rotations); damped Gauss-Newton per frame."""
    model, data = robot.model, mujoco.MjData(robot.model)
    dofs = model.jnt_dofadr[[model.joint(robot.joint_names[j]).id for j in legs]]
    adr = robot.qpos_adr[legs]
    low, high = robot.soft_joint_limits[legs].T  # where smooth_qpos keeps them
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    out = qpos.copy()
    for t in range(len(qpos)):
        data.qpos[:] = out[t]
        for _ in range(iterations):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            rows, errs = [], []
            for k, body in enumerate(feet):
                mujoco.mj_jacBody(model, data, jacp, jacr, body)
                rot = data.xmat[body].reshape(3, 3)
                errs.append(target[0][t, k] - data.xpos[body])
                errs.append(_rotation_error(target[1][t, k], rot))
                rows += [jacp[:, dofs].copy(), jacr[:, dofs].copy()]
            jac, err = np.vstack(rows), np.concatenate(errs)
            if np.abs(err).max() < 1e-6:
                break
            delta = np.linalg.solve(jac.T @ jac + LEG_DAMPING * np.eye(len(dofs)), jac.T @ err)
            delta *= min(1.0, LEG_STEP_RAD / np.abs(delta).max())  # no leap to another branch
            data.qpos[adr] = np.clip(data.qpos[adr] + delta, low, high)
        out[t] = data.qpos
    return out


def _rotation_error(want: np.ndarray, have: np.ndarray) -> np.ndarray:
    """World-frame rotation vector from ``have`` to ``want`` (small angles)."""
    diff = want @ have.T
    return 0.5 * np.array([diff[2, 1] - diff[1, 2], diff[0, 2] - diff[2, 0],
                           diff[1, 0] - diff[0, 1]])
