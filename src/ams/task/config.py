"""Typed task configuration and the named presets (the rows of the paper's Table I).

Reward kernels follow the paper: r = exp(−err / σ) with err a mean squared error, so σ is in
the units of err and adaptive reward shaping can move it by EMA of err. BeyondMimic's
exp(−e²/s²) defaults become σ = s² here (0.3 m → 0.09 m², 0.4 rad → 0.16 rad², ...).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

from ams.robot.g1 import DEFAULT_ROBOT, SOFT_LIMIT_FACTOR, VARIANTS
from ams.robot.model import DECIMATION

BALANCE_SCOPES = ("none", "synthetic", "all")
ACTION_OFFSETS = ("default", "reference", "feedforward")
# The paper's failure rule: a rollout fails once the mean body position error exceeds this.
FAILURE_DEVIATION_M = 0.5
# Reference frames ahead, in policy steps (to 0.5 s), that the teacher and student observe.
LOOK_AHEAD_STEPS = (1, 2, 4, 8, 16, 25)


def check_choice(label: str, value: str, choices: tuple[str, ...]) -> None:
    """Choice fields are checked when a config is built, so a typo never runs silently."""
    if value not in choices:
        from ams.errors import AmsError

        raise AmsError(f"{label} must be one of {', '.join(choices)}, got {value!r}")


@dataclass(frozen=True)
class RewardTerm:
    name: str
    weight: float
    sigma: float | None = None  # kernel width for exp(−err/σ) terms; None for penalties
    prior: bool = False  # a balance prior: applied only where the preset's scope says


@dataclass
class CommandConfig:
    anchor_body: str = "torso_link"
    # Teacher look-ahead in policy steps: to 0.5 s, so a one-leg hold's weight shift is seen
    # coming (paired 60-minute runs, docs/experiments.md "Milestone 2": (1, 2, 4, 8) tracked
    # 1,599 of 3,755 frames and 1 of 9 clips, this 1,818 and 2 of 9).
    future_steps: tuple[int, ...] = LOOK_AHEAD_STEPS
    init_joint_noise: float = 0.05  # rad, added to the reference joints at reset
    init_root_noise: float = 0.02  # m, xy
    max_episode_s: float = 10.0
    # PD targets are `offset + scale·a`: the default pose (BeyondMimic, the paper), the
    # reference's joints at the current frame (residual tracking: zero action replays the
    # reference, so far fewer samples are needed; the student observes those joints too), or
    # "feedforward": those joints plus the offset that supplies the frame's inverse-dynamics
    # torques (task/feedforward.py), so that the stance leg does not sag under the soft gains.
    action_offset: str = "default"
    # PD target = offset + action_scale · effort / kp · a (BeyondMimic/mjlab's G1 scale),
    # a clipped to ±action_clip; the joint-limit penalty starts at soft_limit_factor of
    # each joint's range about its middle.
    action_scale: float = 0.25
    action_clip: float = 10.0
    soft_limit_factor: float = SOFT_LIMIT_FACTOR
    # A robot's command latency, in physics substeps (5 ms each) of each policy period
    # before the new PD targets act, drawn per episode from this range (inclusive; below
    # the decimation). Over DDS a command computed from a state lands at least one physics
    # step later (docs/experiments.md, "Deployment runs"). (0, 0): none, as MuJoCo steps it.
    latency_substeps: tuple[int, int] = (0, 0)
    # The share of episode starts at frame 0 of their clip with the robot at rest (zero
    # root and joint velocities), where a deployed policy takes over from the held pose;
    # the others start on the clip's own state at a frame the start bins draw. A clip that
    # starts mid-motion (CMU 01_03's first frame has joints at 6.3 rad/s) is otherwise
    # never met from rest in training. 0: none.
    rest_start_share: float = 0.0

    def __post_init__(self) -> None:
        from ams.errors import AmsError

        check_choice("command.action_offset", self.action_offset, ACTION_OFFSETS)
        if not 0.0 <= self.rest_start_share < 1.0:
            raise AmsError("task.command.rest_start_share must be in [0, 1), got "
                           f"{self.rest_start_share}")
        low, high = (int(x) for x in self.latency_substeps)
        if not 0 <= low <= high:
            raise AmsError("task.command.latency_substeps must be [low, high] with "
                           f"0 <= low <= high, got {list(self.latency_substeps)}")
        self.latency_substeps = (low, high)


@dataclass
class ObservationConfig:
    history: int = 5  # student: K steps of proprioception
    contact_threshold_n: float = 1.0
    # The student's look-ahead, in policy steps: each such frame's reference joints, its
    # anchor's position in the current reference anchor's frame and its orientation relative
    # to the robot's anchor, all read from the clip as the teacher's future frames are
    # (the teacher sees 0.5 s ahead). () = the current frame only; a streamed reference
    # (teleoperation) has no future frames: distil its student with (). The teacher's steps
    # by default (paired 20-minute students of M60bf2, docs/experiments.md "Milestone 3 on
    # M60bf2": 66.7 % against 33.3 % without, the MoCap clips 2 of 3 against 0).
    student_future_steps: tuple[int, ...] = LOOK_AHEAD_STEPS
    # The base state a G1 has only from a state estimator: the reference anchor's position
    # in the robot's anchor frame and the pelvis's linear velocity in its own frame
    # (BeyondMimic's default policy observes both, its variant without state estimation
    # neither). Without them the student cannot see that it drifted.
    student_base_state: bool = False
    # Distillation only: the student acts on its observation plus uniform noise of this
    # many times BeyondMimic's widths (deploy/layout.py MEASUREMENT_NOISE); its teacher
    # labels from clean privileged observations, and evaluation sees no noise. 0: none.
    student_noise: float = 0.0
    # The same for the teacher's observation during PPO (its actor and critic read one
    # vector; task/observations.py teacher_noise_widths); evaluation sees no noise. 0: none.
    teacher_noise: float = 0.0
    # Distillation only, for a base-state student: the base-state terms carry a wandering
    # error (an Ornstein-Uhlenbeck process per env, zero at each episode's start) of this
    # many times a state estimator's (deploy/layout.py ESTIMATE_ERROR). 0: none.
    student_estimate_error: float = 0.0

    def __post_init__(self) -> None:
        self.student_future_steps = tuple(int(s) for s in self.student_future_steps)
        if any(s < 1 for s in self.student_future_steps):
            from ams.errors import AmsError

            raise AmsError("task.observations.student_future_steps must be positive steps, "
                           f"got {list(self.student_future_steps)}")


@dataclass
class TerminationConfig:
    anchor_height: float = 0.25  # m, |z − ẑ| of the anchor body
    anchor_tilt: float = 0.8  # difference of projected gravity z (BeyondMimic)
    end_effector_height: float = 0.25  # m, feet and hands z deviation
    mean_body_deviation: float = FAILURE_DEVIATION_M
    fall_height: float = 0.2  # m, pelvis below this is a fall
    # rad past any joint's hard limit. MuJoCo's limits are soft (an ankle driven into its
    # stop sinks 0.33 rad past), a robot's are not, and the deployment guard stops a policy
    # JOINT_GUARD_MARGIN_RAD past: set that here to end training episodes where it would.
    # None: no such rule (every run before this option).
    joint_overrun: float | None = None
    # m: end the episode when a foot the reference has lifted (labelled off the floor, its
    # lowest point this far above it) touches anything. A height rule on the ankle body
    # misses a toe left on the floor under a lifted ankle; this sees the contact itself.
    # None: no such rule (every run before this option).
    swing_foot_contact: float | None = None
    # m, the foot- and hand-height rule on synthetic clips only; None: end_effector_height.
    # A balance clip's lagging swing foot is a failure long before 0.25 m, a MoCap jump's
    # hand is not. 0.12 met milestone 1 (two synthetic clips in 20 minutes) at every seed
    # measured (0.25: three of four); on the hour's library the two tie on one guest (three
    # seeds of four each; docs/experiments.md, "Same-guest pairs of the synthetic height
    # rule at four seeds").
    # A run saved before this field existed resumes with None (learn/config.py).
    # (Fields after the positional ones above, which tests construct.)
    end_effector_height_synthetic: float | None = 0.12

    def __post_init__(self) -> None:
        from ams.errors import AmsError

        for name, unit in (("joint_overrun", "rad"), ("swing_foot_contact", "m"),
                           ("end_effector_height_synthetic", "m")):
            value = getattr(self, name)
            if value is not None and not value >= 0:
                raise AmsError(f"task.terminations.{name} must be >= 0 {unit} or null, got "
                               f"{value}")

    @classmethod
    def off(cls) -> TerminationConfig:
        """No rule ever fires (evaluation: the paper's 0.5 m rule is applied afterwards).
        Every field is named, whatever its default: a rule left at a default that fires
        would reset a robot in the middle of its evaluation rollout and score the
        reference state it restarts from (the 0.12 m synthetic height rule did so from
        907ca37 to this fix: tests/test_metrics.py)."""
        never = float("inf")
        return cls(anchor_height=never, anchor_tilt=never, end_effector_height=never,
                   mean_body_deviation=never, fall_height=-never, joint_overrun=None,
                   swing_foot_contact=None, end_effector_height_synthetic=never)


@dataclass
class RandomizationConfig:
    enabled: bool = False
    friction: tuple[float, float] = (0.4, 1.2)  # scale of the floor/foot friction
    mass_scale: tuple[float, float] = (0.9, 1.1)
    com_offset: float = 0.02  # m, torso CoM offset half-range
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    joint_offset: float = 0.01  # rad, default-pose calibration error half-range
    push_interval_s: tuple[float, float] = (1.0, 3.0)
    push_velocity: tuple[float, float, float] = (0.5, 0.5, 0.2)  # m/s x, y, z
    push_angular: float = 0.5  # rad/s
    action_delay_steps: tuple[int, int] = (0, 1)  # policy steps


GENERAL_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("anchor_pos", 0.5, 0.09),
    RewardTerm("anchor_ori", 0.5, 0.16),
    RewardTerm("body_pos", 1.0, 0.09),
    RewardTerm("body_ori", 1.0, 0.16),
    RewardTerm("body_lin_vel", 1.0, 1.0),
    RewardTerm("body_ang_vel", 1.0, 9.87),
    RewardTerm("joint_pos", 0.5, 0.1),
    RewardTerm("action_rate", -0.1),
    RewardTerm("joint_limit", -10.0),
    RewardTerm("undesired_contacts", -0.1),
    RewardTerm("termination", -10.0),
)
# The paper's balance priors (synthetic clips only): the CoM inside the support region,
# the CoM where the reference has it over its feet ("centre-of-mass alignment", σ: 3 cm;
# with it both clips of seed 11 and of seed 12 were tracked end to end within 20 laptop
# minutes, without it no run tracked both: docs/experiments.md, "Both clips end to end in
# 20 minutes"), contacts as labelled.
BALANCE_PRIORS: tuple[RewardTerm, ...] = (
    RewardTerm("com_support", 1.0, 0.0025, prior=True),
    RewardTerm("com_alignment", 1.0, 0.001, prior=True),
    RewardTerm("contact_consistency", 0.5, prior=True),
)
# OmniH2O's reward set (DESIGN.md): exp(−e/σ) with squared e, its own weights.
OMNIH2O_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("joint_pos", 32.0, 0.5),
    RewardTerm("joint_vel", 16.0, 10.0),
    RewardTerm("body_pos_lower", 30.0, 0.5),
    RewardTerm("body_pos_upper", 30.0, 0.03),
    RewardTerm("body_ori", 20.0, 0.1),
    RewardTerm("body_lin_vel", 8.0, 10.0),
    RewardTerm("body_ang_vel", 8.0, 10.0),
    RewardTerm("slippage", -37.5),
    RewardTerm("action_rate", -0.1),
    RewardTerm("joint_limit", -10.0),
    RewardTerm("termination", -250.0),
)
# HuB-style: tracking plus balance priors on every clip, foot slippage penalised.
HUB_TERMS: tuple[RewardTerm, ...] = (
    *GENERAL_TERMS,
    RewardTerm("com_support", 2.0, 0.0025, prior=True),
    RewardTerm("contact_consistency", 1.0, prior=True),
    RewardTerm("slippage", -1.0),
)


@dataclass
class AssistConfig:
    """A spring-damper on the pelvis towards the reference root (a training aid that a
    curriculum fades out; evaluation never has it). Gains per unit mass / inertia: 1/s²
    and 1/s, scaled by the robot's mass and a nominal 0.1 m radius of gyration. The wrench
    is held over a policy period (20 ms), so the damping stays well below 2·m/Δt: with
    20 and 100 1/s policy noise made the simulation diverge."""

    position_gain: float = 100.0  # ω = 10 rad/s
    position_damping: float = 10.0  # ζ = 0.5
    rotation_gain: float = 25.0
    rotation_damping: float = 5.0


@dataclass
class TaskConfig:
    preset: str = "ams"
    robot: str = DEFAULT_ROBOT
    rewards: tuple[RewardTerm, ...] = (*GENERAL_TERMS, *BALANCE_PRIORS)
    balance_scope: str = "synthetic"  # where balance priors apply: none, synthetic, all
    command: CommandConfig = field(default_factory=CommandConfig)
    observations: ObservationConfig = field(default_factory=ObservationConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    assist: AssistConfig | None = None  # off unless a training budget turns it on
    decimation: int = DECIMATION
    # The joints' stops as stiff as MuJoCo keeps stable (robot.model.stiffen_joint_limits)
    # instead of the MJCF's soft ones, which give under load where a robot's do not.
    stiff_joint_limits: bool = False

    def __post_init__(self) -> None:
        check_choice("balance_scope", self.balance_scope, BALANCE_SCOPES)
        check_choice("robot", self.robot, tuple(VARIANTS))


@dataclass
class Runtime:
    """How the task runs on this machine, not what it is: results do not depend on it
    (a test holds compiled and eager steps equal), so it lives outside TaskConfig."""

    # Fuse the per-step torch maths with torch.compile (inductor, C++ on CPU): about 4× less
    # task time per step for a one-off compile of ~30-60 s; off for short runs and tests.
    compile: bool = False
    threads: int | None = None  # physics threads; None: every core
    # The simulator: "cpu" (MuJoCo's C engine on a thread pool, the default) or "warp"
    # (MuJoCo Warp, all environments as the worlds of one model; ams.sim.mujoco_warp).
    backend: str = "cpu"
    # Where the simulator's state, the task's torch maths and the networks live: "cpu" or
    # "cuda[:k]" (with backend "warp": the C engine's state is host memory).
    device: str = "cpu"

    def __post_init__(self) -> None:
        check_choice("runtime.backend", self.backend, SIM_BACKENDS)
        check_device(self.device, self.backend)


SIM_BACKENDS = ("cpu", "warp")


def check_device(device: str, backend: str) -> None:
    """A device torch can name, and one the backend can run on."""
    from ams.errors import AmsError

    kind, _, index = device.partition(":")
    if kind not in ("cpu", "cuda") or (index and not index.isdigit()) or \
            (kind == "cpu" and index):
        raise AmsError(f"runtime.device {device!r}: expected cpu, cuda or cuda:K")
    if kind == "cuda" and backend != "warp":
        raise AmsError(f"runtime.device {device!r} needs runtime.backend 'warp' "
                       "(MuJoCo's C engine steps host memory)")


PRESETS: dict[str, TaskConfig] = {
    "ams": TaskConfig(),
    "general-only": TaskConfig(preset="general-only", rewards=GENERAL_TERMS, balance_scope="none"),
    "all-rewards-all-data": TaskConfig(preset="all-rewards-all-data", balance_scope="all"),
    "omnih2o": TaskConfig(preset="omnih2o", rewards=OMNIH2O_TERMS, balance_scope="none"),
    "hub": TaskConfig(preset="hub", rewards=HUB_TERMS, balance_scope="all"),
}


def task_preset(name: str, **overrides) -> TaskConfig:
    """A fresh copy of a named preset with field overrides."""
    from ams.errors import AmsError

    if name not in PRESETS:
        raise AmsError(f"unknown task preset {name!r}; choose one of {', '.join(PRESETS)}")
    return replace(copy.deepcopy(PRESETS[name]), **overrides)
