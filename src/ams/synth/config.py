"""Generator settings: sampling ranges, cost weights and support rectangles in one dataclass.

Defaults follow the public AMS generator (DESIGN.md), retimed to the library's 50 fps.
Weights multiply squared errors (cost = Σ w·‖e‖²), as in the public generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SynthConfig:
    # Timing: the optimised init→target segment, then a hold, then the segment reversed.
    fps: float = 50.0
    # init→target segment: 3 s. The public generator's 2 s are too fast for the floor: the
    # CoM has to reach the support sole and stop there with the centre of pressure inside the
    # soles (ams.synth.references.lipm_shift). Measured on seed 0: 4 of 16 two-second
    # segments pass the inverse-dynamics check, 15 of 16 three-second ones.
    frames: int = 150
    shift_fraction: float = 0.4  # first part, both feet down: CoM over the support sole
    # Share of the shift over which the centre of pressure moves onto the support sole; the
    # CoM follows it (inverted pendulum) and has settled over the sole by lift-off.
    settle_fraction: float = 0.5
    hold_frames: int = 50
    reverse: bool = True

    # Sampling (metres, relative to the support foot's sole; y points to the swing side).
    swing_x: tuple[float, float] = (-0.4, 0.6)
    swing_abs_y: tuple[float, float] = (0.1, 0.4)
    swing_z: tuple[float, float] = (0.1, 1.0)
    swing_rot: tuple[float, float, float] = (0.3, 0.5, 0.5)  # max |roll|, |pitch|, |yaw| rad
    pelvis_height: tuple[float, float] = (0.30, 0.80)
    knee_bend: tuple[float, float] = (0.3, 1.0)  # initial knee angle (rad); hips/ankles follow
    # Initial hip roll outwards (rad). Wider stances cannot put the CoM over one sole with
    # both feet flat: the other ankle's roll saturates (measured), and the CoM then has to
    # move after lift-off, which needs a centre of pressure outside the sole.
    stance_roll: tuple[float, float] = (-0.05, 0.03)
    upper_body_scale: float = 0.35  # upper-body joints ~ U(limits shrunk to this fraction)
    # Share of each ankle pitch's range, about its middle, that generated motions use (the
    # other joints use the task's soft-limit share, ams.robot.g1.SOFT_LIMIT_FACTOR). The
    # deeper one-leg squats rest their stance ankle on the bound the optimiser is given,
    # and under a squat's load the soft ankle (kp 28.5 N·m/rad) lags its target by up to
    # 0.085 rad: at 0.9 (0.07 rad from the stop) the deepest squats sank onto the stop
    # (docs/experiments.md, "The generator's ankle margin").
    ankle_pitch_share: float = 0.8

    # Stage-1 weights.
    w_support_pos: float = 2.0e4  # public: 600; ours must keep drift < 5 mm
    w_support_rot: float = 5.0e3  # public: 300
    w_swing_pos: float = 10.0
    w_swing_rot: float = 0.2
    w_swing_final: float = 1000.0  # swing position at the end, ramped up over the swing
    w_pelvis_pos: tuple[float, float, float] = (5.0, 5.0, 100.0)  # public z: 20
    w_pelvis_rot: float = 2.0
    w_limits: float = 1.0e4  # public: 500
    w_rest: float = 0.5
    w_vel: float = 5.0
    w_acc: float = 1.0e4  # public: 10; CoM jitter of 1 mm/frame² is 0.18 m of CoP at 50 fps
    w_ground: float = 1.0e5
    ground_margin_m: float = 0.002
    w_self: float = 500.0  # body–body clearance (the G1's capsules), not in the public generator
    self_clearance_m: float = 0.005
    self_margin_m: float = 0.02  # contacts this close are reported to the optimiser
    self_contacts: int = 8  # rows per frame (fixed shape): the deepest contacts

    # Stage-2 additions: CoM ground point and the centre of pressure (cart-table model of
    # the CoM's acceleration) inside the support region, both as squared hinges.
    w_com: float = 1.0e3  # public: 50; the CoM reference is dynamically feasible here
    w_balance: float = 2.0e4
    w_cop: float = 10.0  # a guard: the LIPM CoM reference already keeps the CoP inside

    # Support regions come from the physical sole (ams.robot.support), shrunk by these
    # margins (x, y) for the optimiser so that validation on the whole sole has slack.
    com_margin: tuple[float, float] = (0.035, 0.01)
    cop_margin: tuple[float, float] = (0.03, 0.01)
    epsilon: float = 0.005  # CoM ground point beyond the sole, m
    # The centre of pressure that MuJoCo's inverse dynamics of the finished clip requires:
    # beyond the soles in contact by at most this on every frame, inside the friction cone.
    cop_tolerance_m: float = 0.02

    # Solver.
    stage1_iters: int = 15
    stage2_iters: int = 25
    tol: float = 1e-4

    # Acceptance beyond balance.
    target_tolerance_m: float = 0.05  # swing foot to its target at the end of the segment
    drift_tolerance_m: float = 0.005  # support foot
    floor_tolerance_m: float = 0.005  # penetration of any collision geom
    self_tolerance_m: float = 0.01  # body–body penetration
    limit_violation_rad: float = 0.02  # larger optimiser violations are rejected, not clipped
    velocity_scale: float = 1.0  # joint speeds must stay below this × the motor limits

    @property
    def shift_frames(self) -> int:
        return max(1, round(self.frames * self.shift_fraction))

    @property
    def settle_frames(self) -> int:
        return max(1, min(self.shift_frames, round(self.shift_frames * self.settle_fraction)))


def layout_config(fps: float | None = None, segment_s: float | None = None,
                  hold_s: float | None = None, reverse: bool = True, **overrides: object
                  ) -> SynthConfig:
    """Defaults retimed to ``fps``: the segment and hold keep their durations in seconds
    (each defaults to SynthConfig's)."""
    from ams.errors import AmsError

    base = SynthConfig()
    fps = base.fps if fps is None else fps
    segment_s = base.frames / base.fps if segment_s is None else segment_s
    hold_s = base.hold_frames / base.fps if hold_s is None else hold_s
    if not (math.isfinite(fps) and fps > 0 and math.isfinite(segment_s) and segment_s > 0
            and math.isfinite(hold_s) and hold_s >= 0):
        raise AmsError("--fps and --segment-s must be positive and --hold-s ≥ 0")
    frames = round(segment_s * fps)
    if frames < 6:
        raise AmsError(f"the init→target part needs at least 6 frames, got {frames}")
    return SynthConfig(fps=fps, frames=frames, hold_frames=round(hold_s * fps), reverse=reverse,
                       **overrides)  # type: ignore[arg-type]
