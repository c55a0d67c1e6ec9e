"""One human motion → one G1 clip: resample, scale, IK, ground, filter, label contacts."""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.signal import butter, filtfilt

from ams.motion.clip import Clip, clip_from_joints
from ams.motion.quat import continuous
from ams.retarget.balance_filter import BalanceFilterReport, balance_filter
from ams.retarget.feasibility import Measures, Report, Rules, evaluate, measure
from ams.retarget.flight_filter import FlightFilterReport, flight_filter
from ams.retarget.ik import FrameIK, solve_clip
from ams.retarget.skeletons import SkeletonMap
from ams.retarget.sources import HumanMotion
from ams.retarget.targets import K, Targets, body_scale, build_targets
from ams.robot import Robot


@dataclass
class Result:
    """Retargeted clips (one per kept segment) with everything the report and plot need."""

    name: str
    origin: str
    clips: list[Clip]
    report: Report
    targets: Targets  # all frames, G1 scale
    qpos: np.ndarray  # (T, nq) all frames, after grounding
    measures: Measures
    balance: list[BalanceFilterReport] = field(default_factory=list)  # one per clip
    flights: list[FlightFilterReport] = field(default_factory=list)  # one per clip
    time_scale: float = 1.0  # robot seconds per human second (Froude retiming: √scale)

    def summary(self) -> dict:
        """Per-clip numbers, over kept frames (JSON-ready)."""
        keep = self.report.kept_mask
        m = self.measures
        out = {"name": self.name, "source": self.origin, "frames_in": self.report.frames,
               "frames_kept": self.report.kept, "reason": self.report.reason(),
               "clips": [c.name for c in self.clips], **self.report.to_json()}
        if keep.any():
            soles = m.sole_z[keep][self.targets.contacts[keep]]
            out.update({
                "ee_error_mean_m": round(float(m.ee_error[keep].mean()), 5),
                "ee_error_max_m": round(float(m.ee_error[keep].max()), 5),
                "contact_sole_max_m": round(float(np.abs(soles).max()) if soles.size else 0, 5),
                "penetration_max_m": round(float(max(0.0, -m.lowest_foot[keep].min())), 5),
            })
        if self.balance:
            out["balance_filter"] = {c.name: r.to_json()
                                     for c, r in zip(self.clips, self.balance, strict=True)}
        if self.time_scale != 1.0:
            out["time_scale"] = round(self.time_scale, 4)
        if self.flights:
            out["flight_filter"] = {c.name: r.to_json()
                                    for c, r in zip(self.clips, self.flights, strict=True)}
        return out


# Zero-phase low-pass cutoff for human keypoints and for the robot motion the IK makes of
# them: the 6 Hz of gait biomechanics. Unfiltered, CMU keypoints resampled to 50 Hz put a
# median 7 m/s² (p99 37) on a near-still pelvis, and the warm-started IK doubles the peaks:
# references a robot cannot follow, whose finite-difference velocities are noise.
SMOOTHING_HZ = 6.0


def lowpass(x: np.ndarray, fps: float, cutoff_hz: float | None = SMOOTHING_HZ) -> np.ndarray:
    """A second-order Butterworth filter run forwards and backwards along axis 0 (no lag)."""
    if cutoff_hz is None or cutoff_hz >= fps / 2 or len(x) < 4:
        return x
    b, a = butter(2, cutoff_hz / (fps / 2))
    return filtfilt(b, a, x, axis=0, padlen=min(3 * max(len(a), len(b)), len(x) - 1))


def smooth_qpos(qpos: np.ndarray, robot: Robot, fps: float,
                cutoff_hz: float | None = SMOOTHING_HZ) -> np.ndarray:
    """Low-pass a free-floating robot's motion: root position, root orientation (sign-
    continuous quaternions, renormalised) and joints, kept inside the soft ranges the IK
    keeps them in (where the tracking task's joint-limit penalty is zero)."""
    out = qpos.copy()
    out[:, :3] = lowpass(qpos[:, :3], fps, cutoff_hz)
    quat = lowpass(continuous(qpos[:, 3:7]), fps, cutoff_hz)
    out[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    low, high = robot.soft_joint_limits.T
    out[:, robot.qpos_adr] = np.clip(lowpass(qpos[:, robot.qpos_adr], fps, cutoff_hz),
                                     low, high)
    return out


def resample_points(points: np.ndarray, src_fps: float, fps: float) -> np.ndarray:
    """Linear resampling of (T, K, 3) keypoints from ``src_fps`` to ``fps``."""
    times = np.arange(len(points)) / src_fps
    new = np.arange(0.0, times[-1] + 1e-9, 1.0 / fps)
    flat = points.reshape(len(points), -1)
    out = np.stack([np.interp(new, times, flat[:, c]) for c in range(flat.shape[1])], axis=1)
    return out.reshape(len(new), *points.shape[1:])


def _sole_heights(ik: FrameIK, qpos: np.ndarray) -> np.ndarray:
    model, data = ik.model, mujoco.MjData(ik.model)
    sites = [model.site(s).id for s in ik.robot.foot_sites]
    heights = np.empty((len(qpos), 2))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        heights[t] = data.site_xpos[sites, 2]
    return heights


def ground(qpos: np.ndarray, soles: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Shift the root so the lowest foot in contact is on the floor on every contact frame."""
    lowest = np.where(contacts, soles, np.inf).min(axis=1)
    known = contacts.any(axis=1)
    if not known.any():
        return qpos
    frames = np.arange(len(qpos))
    out = qpos.copy()
    out[:, 2] -= np.interp(frames, frames[known], lowest[known])
    return out


def retarget_points(name: str, origin: str, points: np.ndarray, src_fps: float,
                    robot: Robot, fps: float = 50.0, rules: Rules | None = None,
                    ik: FrameIK | None = None,
                    smoothing_hz: float | None = SMOOTHING_HZ,
                    balance: bool = True, ballistic: bool = False,
                    froude: bool = False) -> Result:
    """Retarget keypoints (T, K, 3) at ``src_fps`` onto ``robot`` at ``fps``, then filter
    (``smoothing_hz=None``: no low-pass, the raw IK motion); ``froude``: time scaled by
    the square root of the body scale, as lengths are, so that gravity stays g (a human
    jump scaled in space only falls at ≈ 0.75 g; off by default: clips become ≈ 13 %
    shorter and faster); ``ballistic``: each kept
    clip's flights made free falls (`ams.retarget.flight_filter`; off by default: the
    jumps it makes are higher, and its paired hour tracked no more clips), then
    ``balance``: its supported frames through the dynamics filter
    (`ams.retarget.balance_filter`), which leaves flights unaccelerated."""
    ik = ik or FrameIK(robot)
    time_scale = float(np.sqrt(body_scale(points, ik.skeleton))) if froude else 1.0
    if np.isfinite(time_scale):  # non-finite keypoints: build_targets names the problem
        src_fps = src_fps / time_scale
    # Filtered before resampling, so that noise above the new Nyquist rate cannot alias.
    points = lowpass(points, src_fps, smoothing_hz)
    points = resample_points(points, src_fps, fps) if abs(src_fps - fps) > 1e-6 else points
    targets = build_targets(points, ik.skeleton, fps)
    qpos = smooth_qpos(solve_clip(ik, targets, fps), robot, fps, smoothing_hz)
    qpos = ground(qpos, _sole_heights(ik, qpos), targets.contacts)
    joint_pos = qpos[:, robot.qpos_adr]
    joint_vel = np.gradient(joint_pos, 1.0 / fps, axis=0)
    ee = np.concatenate([targets.points[:, [K["left_wrist"], K["right_wrist"]]],
                         targets.foot_pos], axis=1)
    measures = measure(robot, ik.model, qpos, ee, targets.contacts, fps)
    report = evaluate(robot, joint_pos, joint_vel, targets.contacts, measures, fps, rules)
    clips, balanced, flights = [], [], []
    for k, (a, b) in enumerate(report.segments):
        piece = qpos[a:b]
        if ballistic:
            piece, flown = flight_filter(robot, piece, targets.contacts[a:b], fps)
            flights.append(flown)
        if balance:
            piece, filtered = balance_filter(robot, piece, targets.contacts[a:b], fps)
            balanced.append(filtered)
        clips.append(clip_from_joints(
            robot, name=segment_name(name, k, len(report.segments)), fps=fps,
            root_pos=piece[:, :3], root_quat=piece[:, 3:7],
            joint_pos=piece[:, robot.qpos_adr], source="mocap",
            contacts=targets.contacts[a:b]))
    return Result(name, origin, clips, report, targets, qpos, measures, balanced, flights,
                  time_scale)


def segment_name(name: str, index: int, count: int) -> str:
    """The clip name of one kept segment: the source's name, suffixed when there are several."""
    return name if count == 1 else f"{name}_part{index}"


def retarget_motion(human: HumanMotion, robot: Robot, fps: float = 50.0,
                    skeleton: SkeletonMap | None = None, rules: Rules | None = None,
                    ik: FrameIK | None = None, balance: bool = True,
                    ballistic: bool = False, froude: bool = False) -> Result:
    """Retarget one human clip (any source) onto ``robot``."""
    return retarget_points(human.name, human.origin, human.keypoints(skeleton), human.fps,
                           robot, fps, rules, ik, balance=balance, ballistic=ballistic,
                           froude=froude)
