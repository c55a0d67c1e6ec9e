"""Ballistic flights for retargeted jumps: the smallest smooth shift of the body that makes
its centre of mass fall freely wherever no foot is labelled down.

A retargeted jump is not a free fall. The human's keypoints are scaled to the G1 in space
but not in time, so a flight's CoM accelerates at the scale times g (≈ 0.75 g), and the
6 Hz low-pass smears the push-off and the landing impact into the frames where both feet
are already up: CMU 01_01 (eight jumps) as retargeted asks the floor for force on
189 frames with no foot down, up to 0.48 s at a stretch (`ams motion check --dynamic`).
No policy can follow that as written: in the air nothing pushes.

Filter: one banded least-squares problem per axis for a shift δ(t) of the root position,
the legs' joints re-solved on supported frames so that the feet keep their poses. Rows:
on every flight frame the CoM's acceleration plus δ̈ equals (0, 0, −g) (heavily weighted);
on supported frames δ̈ is small (the floor can push, but smoothly); everywhere δ is small.
A flight then takes off faster from a deeper crouch and lands into a deeper one, as a
person of the G1's size would have to. Passes re-measure the CoM (feet held, a pelvis
shift moves it by less than the shift). Where the legs cannot reach the floor from the
shifted pelvis (a crouch at its ankle stop) or a flight would dip a foot into it, the next
pass pins that frame's height to what the floor allows. The filtered motion is kept only if
it meets the floor rule and leaves fewer frames that need force with no foot down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csc_matrix, csr_matrix, diags, vstack
from scipy.sparse.linalg import spsolve

from ams.retarget.balance_filter import LEG_JOINT_WORDS, feet_and_com, hold_feet
from ams.robot.dynamics import GRAVITY, unsupported_frames
from ams.robot.floor import FLOOR_TOLERANCE_M, floor_problems, geom_low_points
from ams.robot.kinematics import Kinematics, forward_kinematics
from ams.robot.model import Robot


@dataclass(frozen=True)
class FlightFilterConfig:
    """Weights of the least-squares rows; accelerations in m/s², shifts in metres."""

    passes: int = 8
    w_flight: float = 100.0  # per m/s² of CoM acceleration off free fall, on a flight frame
    w_stance: float = 0.01  # per m/s² of shift acceleration on a frame with a foot down
    w_shift: float = 1.0  # per metre of shift
    w_pin: float = 30.0  # per metre off the height the floor allows, on a pinned frame
    pin_tolerance_m: float = 0.003  # a frame this far off the floor rule gets pinned
    leg_iterations: int = 8


@dataclass
class FlightFilterReport:
    """Frames with no foot labelled down, how many of them need ground force before and
    after the filter, the largest root shift and the largest foot displacement on a
    supported frame."""

    flight_frames: int
    unsupported_before: int
    unsupported_after: int
    max_shift_m: float
    max_foot_error_m: float

    def to_json(self) -> dict:
        return {k: (int(v) if isinstance(v, (int, np.integer)) else round(float(v), 4))
                for k, v in self.__dict__.items()}


def flight_filter(robot: Robot, qpos: np.ndarray, contacts: np.ndarray, fps: float,
                  cfg: FlightFilterConfig | None = None
                  ) -> tuple[np.ndarray, FlightFilterReport]:
    """The filtered (T, nq) motion of ``qpos`` (T, nq) with feet ``contacts`` (T, 2)."""
    cfg = cfg or FlightFilterConfig()
    contacts = np.asarray(contacts, dtype=bool)
    flight = np.logical_not(contacts.any(axis=1))
    before = int(unsupported_frames(robot, qpos, contacts, fps).sum())
    if len(qpos) < 3 or not flight.any() or before == 0:
        return qpos, FlightFilterReport(int(flight.sum()), before, before, 0.0, 0.0)
    feet = [robot.model.body(b).id for b in robot.foot_bodies]
    legs = np.array([i for i, name in enumerate(robot.joint_names)
                     if any(word in name for word in LEG_JOINT_WORDS)])
    foot_pos, foot_mat, _ = feet_and_com(robot, qpos)
    stance = ~flight
    free_fall = np.array([0.0, 0.0, -GRAVITY])
    shift = np.zeros((len(qpos), 3))
    pin = np.full(len(qpos), np.nan)  # pinned height shift per frame (NaN: free)
    kin = _forward(robot, qpos)  # of ``out``, the motion of the current pass
    raise_before = _floor_violation(robot, kin, contacts)  # the input's own few mm
    out = qpos
    for _ in range(cfg.passes):
        pinned = np.flatnonzero(~np.isnan(pin))
        acc = (kin.com[2:] - 2 * kin.com[1:-1] + kin.com[:-2]) * fps**2
        # Pins hold only the height: the floor-plane axes share one system without them.
        planar, height = _system(flight, pinned[:0], fps, cfg), _system(flight, pinned, fps, cfg)
        for axis in range(3):
            # Rows of flight frames ask δ̈ for what the CoM lacks of free fall.
            rows = pinned if axis == 2 else pinned[:0]
            system, weight = height if axis == 2 else planar
            want = np.where(flight[1:-1], free_fall[axis] - acc[:, axis], 0.0)
            rhs = np.concatenate([weight * want, -cfg.w_shift * shift[:, axis],
                                  cfg.w_pin * (pin[rows] - shift[rows, axis])])
            shift[:, axis] += spsolve((system.T @ system).tocsc(), system.T @ rhs)
        out = qpos.copy()
        out[:, :3] += shift
        out[stance] = hold_feet(robot, out[stance], (foot_pos[stance], foot_mat[stance]),
                                feet, legs, cfg.leg_iterations)
        kin = _forward(robot, out)
        raise_by = _floor_violation(robot, kin, contacts) - raise_before
        off = np.abs(raise_by) > cfg.pin_tolerance_m
        pin[off] = shift[off, 2] + raise_by[off]
    after = int(unsupported_frames(robot, out, contacts, fps).sum())
    if after >= before or floor_problems(robot, kin.body_pos, kin.body_quat, contacts):
        return qpos, FlightFilterReport(int(flight.sum()), before, before, 0.0, 0.0)
    held, _, _ = feet_and_com(robot, out)
    foot_error = float(np.linalg.norm(held - foot_pos, axis=-1)[stance].max(initial=0.0))
    return out, FlightFilterReport(int(flight.sum()), before, after,
                                   float(np.abs(shift).max()), foot_error)


def _forward(robot: Robot, qpos: np.ndarray) -> Kinematics:
    return forward_kinematics(robot, qpos[:, :3], qpos[:, 3:7], qpos[:, robot.qpos_adr])


def _floor_violation(robot: Robot, kin: Kinematics, contacts: np.ndarray) -> np.ndarray:
    """(T,) how far each frame's body must rise (negative: sink) for the floor rule: the
    labelled feet on z = 0 (the legs could not reach it), no geom below it."""
    low, foot = geom_low_points(robot, kin.body_pos, kin.body_quat)
    soles = np.stack([low[:, foot == k].min(axis=1) for k in range(2)], axis=1)
    labelled = np.where(contacts, soles, np.nan)
    worst = np.take_along_axis(np.nan_to_num(labelled),
                               np.abs(np.nan_to_num(labelled)).argmax(1)[:, None], 1)[:, 0]
    raise_by = -worst
    sunk = -low.min(axis=1)
    return np.where(sunk > FLOOR_TOLERANCE_M / 2, np.maximum(raise_by, sunk), raise_by)


def _system(flight: np.ndarray, pinned: np.ndarray, fps: float, cfg: FlightFilterConfig
            ) -> tuple[csc_matrix, np.ndarray]:
    """The weighted least-squares matrix (δ̈ rows, δ rows, then a row per frame in
    ``pinned``) and the δ̈ rows' weights."""
    frames = len(flight)
    second = diags([np.ones(frames - 2), -2 * np.ones(frames - 2), np.ones(frames - 2)],
                   [0, 1, 2], shape=(frames - 2, frames)) * fps**2
    weight = np.where(flight[1:-1], cfg.w_flight, cfg.w_stance)
    pins = csr_matrix((np.full(len(pinned), cfg.w_pin), (np.arange(len(pinned)), pinned)),
                      shape=(len(pinned), frames))
    return vstack([diags(weight) @ second, cfg.w_shift * diags(np.ones(frames)),
                   pins]).tocsc(), weight

