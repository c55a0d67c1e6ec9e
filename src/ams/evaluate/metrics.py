"""The paper's metrics (Sec. IV-A, OmniH2O/PHC conventions) on recorded rollouts.

A rollout holds, per frame, the robot's and the reference's tracked body positions (world
frame, root first), measured and reference foot contacts, and the feet's velocities.

- Success: a rollout fails at the first frame whose mean body-position deviation exceeds
  0.5 m; errors of a failed rollout are counted up to and including that frame.
- Failure cause (ours, not the paper's): "fall" when within a second of the failure frame
  the pelvis drops below half the reference's pelvis height; "drift" otherwise: the robot
  is upright but in the wrong place, as after jumps landed short. (The rollout runs to the
  clip's end, so the frames after a failure are there to look at.)
- g-MPJPE (mm): mean ‖p − p̂‖ over bodies and frames, world frame.
- MPJPE (mm): the same after subtracting each side's root position.
- Contact mismatch (%): frames where any foot's measured contact differs from the label.
- Slippage (m/s): mean horizontal foot speed over the (frame, foot) pairs in contact.
- Joint overrun (rad, ours): the farthest any joint goes past its range up to the failure.
  MuJoCo's joint limits are soft (a loaded ankle sinks 0.1 rad past its stop), a robot's
  are not, and the bridge's guard stops a policy 0.05 rad past (DeployConfig): a policy that
  tracks in simulation by leaning past a stop shows it here.

Aggregates over many rollouts weight every frame equally ("averaged over all frames of all
motions"); success is the share of rollouts that never failed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ams.task.config import FAILURE_DEVIATION_M

FALL_WINDOW_S = 1.0  # a fall shows within this time of the failure frame ...
FALL_HEIGHT_SHARE = 0.5  # ... as the pelvis below this share of the reference's height


@dataclass
class Rollout:
    name: str
    source: str
    split: str
    body_pos: np.ndarray  # (T, B, 3) robot
    ref_body_pos: np.ndarray  # (T, B, 3)
    contacts: np.ndarray  # (T, 2) bool measured
    ref_contacts: np.ndarray  # (T, 2) bool
    foot_vel: np.ndarray  # (T, 2, 3)
    qpos: np.ndarray | None = None  # (T, nq) the robot's MuJoCo state, for `ams view`
    fps: float = 50.0  # frames per second of the arrays (the clip's)
    # The clip's frames to compare; the arrays are shorter when the rollout stopped after
    # its failure (evaluate/rollout.py's stop_after_failure). None: as long as the arrays.
    clip_frames: int | None = None
    joint_overrun: np.ndarray | None = None  # (T,) rad past the range, the farthest joint


@dataclass
class RolloutMetrics:
    name: str
    source: str
    split: str
    success: bool
    frames: int  # frames counted (up to the failure frame)
    g_mpjpe_mm: float
    mpjpe_mm: float
    contact_mismatch_pct: float
    slippage_m_s: float
    max_deviation_m: float = 0.0  # the worst frame's mean body error, up to the failure
    failure_cause: str = ""  # "", "drift" or "fall" (module docstring)
    joint_overrun_rad: float = 0.0  # the farthest past a joint's range (module docstring)
    # Sums for frame-weighted aggregation.
    g_sum: float = 0.0
    l_sum: float = 0.0
    mismatch_frames: int = 0
    slip_sum: float = 0.0
    contact_samples: int = 0


def body_errors(body_pos: np.ndarray, ref_body_pos: np.ndarray) -> np.ndarray:
    """(..., B) each body's distance to its reference; the failure rule reads their mean."""
    return np.linalg.norm(body_pos - ref_body_pos, axis=-1)


def joint_overrun(joint_pos: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """(...,) how far the farthest joint is past its range (0 inside); ``joint_pos``
    (..., J), ``limits`` (J, 2)."""
    past = np.maximum(limits[:, 0] - joint_pos, joint_pos - limits[:, 1])
    return np.maximum(past.max(axis=-1), 0.0)


def evaluate_rollout(r: Rollout, threshold: float = FAILURE_DEVIATION_M) -> RolloutMetrics:
    error = body_errors(r.body_pos, r.ref_body_pos)  # (T, B)
    deviation = error.mean(axis=1)
    over = np.flatnonzero(deviation > threshold)
    success = len(over) == 0
    frames = len(deviation) if success else int(over[0]) + 1
    error = error[:frames]
    local = np.linalg.norm((r.body_pos - r.body_pos[:, :1]) - (r.ref_body_pos
                                                              - r.ref_body_pos[:, :1]), axis=-1)
    local = local[:frames]
    cause = "" if success else _failure_cause(r, frames - 1)
    mismatch = np.any(r.contacts[:frames] != r.ref_contacts[:frames], axis=1)
    in_contact = r.contacts[:frames]
    speed = np.linalg.norm(r.foot_vel[:frames, :, :2], axis=-1)
    slip_sum = float(speed[in_contact].sum())
    samples = int(in_contact.sum())
    return RolloutMetrics(
        name=r.name, source=r.source, split=r.split, success=success, frames=frames,
        g_mpjpe_mm=float(error.mean() * 1000), mpjpe_mm=float(local.mean() * 1000),
        contact_mismatch_pct=float(mismatch.mean() * 100),
        slippage_m_s=slip_sum / samples if samples else 0.0,
        max_deviation_m=float(deviation[:frames].max()) if frames else 0.0,
        failure_cause=cause,
        joint_overrun_rad=float(r.joint_overrun[:frames].max())
        if r.joint_overrun is not None and frames else 0.0,
        g_sum=float(error.mean(axis=1).sum()), l_sum=float(local.mean(axis=1).sum()),
        mismatch_frames=int(mismatch.sum()), slip_sum=slip_sum, contact_samples=samples)


def _failure_cause(r: Rollout, frame: int) -> str:
    window = slice(frame, frame + max(1, round(FALL_WINDOW_S * r.fps)) + 1)
    pelvis, ref_pelvis = r.body_pos[window, 0, 2], r.ref_body_pos[window, 0, 2]
    return "fall" if np.any(pelvis < FALL_HEIGHT_SHARE * ref_pelvis) else "drift"


def aggregate(results: list[RolloutMetrics]) -> dict[str, float]:
    """Frame-weighted errors and the success rate of a group of rollouts."""
    if not results:
        return {}
    frames = sum(r.frames for r in results)
    samples = sum(r.contact_samples for r in results)
    return {
        "motions": len(results),
        "frames": frames,
        "success_pct": 100.0 * sum(r.success for r in results) / len(results),
        "g_mpjpe_mm": 1000.0 * sum(r.g_sum for r in results) / frames,
        "mpjpe_mm": 1000.0 * sum(r.l_sum for r in results) / frames,
        "contact_mismatch_pct": 100.0 * sum(r.mismatch_frames for r in results) / frames,
        "slippage_m_s": sum(r.slip_sum for r in results) / samples if samples else 0.0,
    }


def by_split(results: list[RolloutMetrics]) -> dict[str, dict[str, float]]:
    """Table I groups: MoCap, Synthetic, All (of the evaluated split), OOD when present."""
    groups = {
        "mocap": [r for r in results if r.source == "mocap" and r.split != "ood"],
        "synthetic": [r for r in results if r.source == "synthetic" and r.split != "ood"],
        "all": [r for r in results if r.split != "ood"],
        "ood": [r for r in results if r.split == "ood"],
    }
    return {k: aggregate(v) for k, v in groups.items() if v}
