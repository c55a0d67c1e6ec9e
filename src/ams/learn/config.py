"""Training configuration: PPO settings of the field, the Table I presets, compute budgets."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ams.errors import AmsError
from ams.learn.adaptive_sampling import AdaptiveSamplingConfig
from ams.learn.curriculum import AssistCurriculum, TerminationCurriculum
from ams.learn.reward_shaping import RewardShapingConfig
from ams.learn.start_bins import StartBinsConfig
from ams.task.config import Runtime, TaskConfig, check_choice, task_preset

SYMMETRY_MODES = ("none", "augment", "loss")


@dataclass
class PpoConfig:
    """BeyondMimic/mjlab's PPO (DESIGN.md): 24 steps per env, adaptive lr on KL 0.01,
    5 epochs × 4 minibatches, entropy 0.005, ELU MLP, observation normalisation."""

    num_steps_per_env: int = 24
    learning_rate: float = 1e-3
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    entropy_coef: float = 0.005
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_std: float = 1.0
    # Left-right mirror symmetry (ams.task.mirror via rsl-rl's symmetry extension):
    # "augment" adds the mirror image of every minibatch sample, "loss" penalises the
    # policy's disagreement with its mirrored self, "none" neither.
    symmetry: str = "none"
    mirror_loss_coef: float = 1.0
    # The update's forward and backward passes in bfloat16 (rsl-rl's autocast; the weights,
    # the optimiser and the losses stay float32). Fast only where the CPU multiplies bf16
    # in hardware (AMX, AVX-512 BF16); elsewhere there is nothing to gain from it.
    mixed_precision: bool = False
    # The fixed learning rate falls linearly to this fraction of itself over the run's
    # budget (its time limit or max_iterations, whichever ends first: Trainer.progress);
    # None: it stays constant.
    final_lr_factor: float | None = None

    def __post_init__(self) -> None:
        check_choice("ppo.schedule", self.schedule, ("fixed", "adaptive"))
        check_choice("ppo.symmetry", self.symmetry, SYMMETRY_MODES)
        if self.final_lr_factor is not None and not (
                0.0 <= self.final_lr_factor <= 1.0 and self.schedule == "fixed"):
            raise AmsError(f"ppo.final_lr_factor must be in [0, 1] with the fixed schedule, "
                           f"got {self.final_lr_factor} with {self.schedule!r}")


@dataclass
class TrainConfig:
    preset: str = "ams"
    budget: str = "laptop"
    task: TaskConfig = field(default_factory=TaskConfig)
    runtime: Runtime = field(default_factory=Runtime)  # compile, threads: not the MDP
    ppo: PpoConfig = field(default_factory=PpoConfig)
    adaptive_sampling: AdaptiveSamplingConfig | None = field(
        default_factory=AdaptiveSamplingConfig)
    reward_shaping: RewardShapingConfig | None = field(default_factory=RewardShapingConfig)
    termination_curriculum: TerminationCurriculum | None = None
    assist_curriculum: AssistCurriculum | None = None  # needs task.assist
    # Failure-aware start frames within each clip (learn/start_bins.py); None: uniform.
    start_bins: StartBinsConfig | None = field(default_factory=StartBinsConfig)
    # DAgger is supervised regression: rsl-rl Distillation's 1e-3, whatever PPO's rate is.
    distill_learning_rate: float = 1e-3
    # Passes over each rollout, and policy steps whose summed loss make one optimiser step
    # (None: the whole rollout, rsl-rl's one step per pass). At 128 envs a rollout is
    # 3,072 labelled states; 2 × 6 steps instead of 1 cost 0.04 s per iteration and, from
    # the same teacher in 20 minutes, raised the student's best success 22.2 → 55.6 %, the
    # teacher's (docs/experiments.md "Milestone 2", the student).
    # 4 passes and a 512-256-128 student (the laptop teacher's net is 256-128-128): from
    # M60e3s0 in 20 minutes, 88.9 % in all four runs at 2 passes and the teacher's size
    # (each sank onto the stance ankle's limit in the deepest one-leg squat) -> 100 %, the
    # teacher's, at seed 0, 77.8 and 88.9 % at seeds 1 and 2 (docs/experiments.md
    # "Milestone 3 on M60e3s0"). A new student takes these (DISTILL_FIELDS) from today's
    # defaults or --set, not from its teacher's config.json, where they were never used.
    distill_epochs: int = 4
    distill_gradient_length: int | None = 4
    student_hidden_dims: tuple[int, ...] = (512, 256, 128)
    # distill_learning_rate falls linearly to this fraction of itself over the budget, as
    # ppo.final_lr_factor does PPO's; None: constant.
    distill_final_lr_factor: float | None = None
    num_envs: int = 64
    max_iterations: int = 1000
    time_limit_min: float | None = None
    save_interval: int = 50  # iterations between checkpoints ...
    save_interval_min: float = 5.0  # ... and at least this often in minutes
    # Every this many iterations, the paper's success from frame 0 of every training clip
    # (ams.evaluate.curve), logged beside the training episodes; 0: off.
    eval_interval: int = 50
    seed: int = 0
    # The deployable policy (frame-0 evaluation, best.pt, ams eval/export, the student's
    # teacher) is an exponential moving average of the trained policy's weights with this
    # decay per iteration (learn/policy_average.py); None: the trained policy itself.
    policy_average: float | None = None

    def __post_init__(self) -> None:
        # rsl-rl divides by the steps of an update and steps every `gradient_length`
        # policy steps: zero would fail at the first update, after the run folder exists.
        if self.distill_epochs < 1 or (self.distill_gradient_length is not None
                                       and self.distill_gradient_length < 1):
            raise AmsError(f"distill_epochs and distill_gradient_length must be at least 1, "
                           f"got {self.distill_epochs} and {self.distill_gradient_length}")
        if self.distill_final_lr_factor is not None and not 0.0 <= \
                self.distill_final_lr_factor <= 1.0:
            raise AmsError(f"distill_final_lr_factor must be in [0, 1], "
                           f"got {self.distill_final_lr_factor}")


@dataclass(frozen=True)
class TableRow:
    """One row of the paper's Table I: the task preset (rewards and where the balance
    priors apply), whether adaptive sampling and adaptive reward shaping run, its label."""

    task: str
    adaptive_sampling: bool
    reward_shaping: bool
    label: str


# The one registry of Table I's rows: `ams train --preset`, `ams ablate` and `ams table`
# read it (the CLI's help lists the same names; a test keeps them equal).
TRAIN_PRESETS: dict[str, TableRow] = {
    "ams": TableRow("ams", True, True, "AMS (ours)"),
    "general-only": TableRow("general-only", True, True, "AMS w/ General Rewards Only"),
    "all-rewards-all-data": TableRow("all-rewards-all-data", True, True,
                                     "AMS w/ All Rewards for All Data"),
    "no-as": TableRow("ams", False, True, "AMS w/o Adaptive Sampling"),
    "no-ars": TableRow("ams", True, False, "AMS w/o Adaptive Reward Shaping"),
    "no-adaptive": TableRow("ams", False, False, "AMS w/o Adaptive Learning (AS+ARS)"),
    "omnih2o": TableRow("omnih2o", False, False, "OmniH2O"),
    "hub": TableRow("hub", False, False, "HuB"),
}


@dataclass(frozen=True)
class Budget:
    """A compute budget: the sizes and settings a run of that scale starts from."""

    num_envs: int
    max_iterations: int
    time_limit_min: float | None
    ppo: PpoConfig
    action_offset: str
    compile: bool
    termination_curriculum: TerminationCurriculum | None
    # The PPO update in bfloat16 (PpoConfig.mixed_precision); None: where the CPU does it
    # in hardware, resolved when a run's config is made (config.json records the choice).
    mixed_precision: bool | None = False
    policy_average: float | None = None  # TrainConfig.policy_average


# `gpu` is the field's scale and settings. `laptop` fits 2 CPU cores and ~150× fewer
# samples: residual actions about the reference, less exploration noise and a fixed
# learning rate. With 3,072 samples per iteration rsl-rl's KL-adaptive rate falls to its
# 1e-5 floor within the first iteration and stays there (measured: KL > 0.02 even at
# 1e-5); a fixed 3e-4 gave ~10 % longer episodes after 200 iterations. The termination
# curriculum tracked ~3.5 % more evaluation frames after 15 minutes in two paired runs.
# On a CPU with AMX the bfloat16 update is 27 % faster (`ams bench train`) and steps the
# policy where the float32 one does (cosine 0.999 from the same rollout).
# The rate falling to a tenth over the time budget, paired with a constant one on the
# milestone-2 library (docs/experiments.md, "Milestone 2"), raised the best frame-0
# success 55.6 -> 66.7 % in 60 min.
# 3 PPO epochs instead of 5: the float32 update, the larger part of an iteration on a CPU
# without bfloat16, costs 0.28 s instead of 0.52, and on the milestone-2 library both
# 60-minute runs (seeds 1 and 2) reached 88.9 % (5 epochs: 88.9 and 66.7 %, seeds 1, 0).
BUDGETS: dict[str, Budget] = {
    "laptop": Budget(num_envs=128, max_iterations=100_000, time_limit_min=55.0,
                     ppo=PpoConfig(hidden_dims=(256, 128, 128), init_std=0.5,
                                   schedule="fixed", learning_rate=3e-4,
                                   final_lr_factor=0.1, num_learning_epochs=3),
                     action_offset="reference", compile=True,
                     termination_curriculum=TerminationCurriculum(start_scale=2.0,
                                                                  iterations=600),
                     mixed_precision=None, policy_average=0.99),
    "gpu": Budget(num_envs=4096, max_iterations=30000, time_limit_min=None, ppo=PpoConfig(),
                  action_offset="default", compile=True, termination_curriculum=None),
}


def cpu_multiplies_bfloat16() -> bool:
    """Whether this CPU has bfloat16 matrix instructions (AMX tiles or AVX-512 BF16), which
    an autocast update needs to be faster than float32 (measured on an AMX Xeon)."""
    import torch

    cpu = torch.cpu
    return any(bool(getattr(cpu, probe, lambda: False)())
               for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))


def train_config(preset: str = "ams", budget: str = "laptop", compile: bool | None = None,
                 symmetry: str | None = None, action_offset: str | None = None,
                 settings: list[str] | None = None, **overrides) -> TrainConfig:
    """The resolved configuration of a preset under a budget, with overrides on top;
    ``compile`` (torch.compile of the task maths), ``symmetry`` (PpoConfig.symmetry) and
    ``action_offset`` (CommandConfig.action_offset) default to the budget's choice;
    ``settings`` (``KEY=VALUE``, see apply_overrides) go last."""
    if preset not in TRAIN_PRESETS:
        raise AmsError(f"unknown preset {preset!r}; choose one of {', '.join(TRAIN_PRESETS)}")
    if budget not in BUDGETS:
        raise AmsError(f"unknown budget {budget!r}; choose one of {', '.join(BUDGETS)}")
    row = TRAIN_PRESETS[preset]
    spec = BUDGETS[budget]
    task = task_preset(row.task)
    task.command = dataclasses.replace(task.command,
                                       action_offset=action_offset or spec.action_offset)
    ppo = spec.ppo if symmetry is None else dataclasses.replace(spec.ppo, symmetry=symmetry)
    mixed = cpu_multiplies_bfloat16() if spec.mixed_precision is None else spec.mixed_precision
    ppo = dataclasses.replace(ppo, mixed_precision=mixed)
    cfg = TrainConfig(
        preset=preset, budget=budget, task=task, time_limit_min=spec.time_limit_min,
        runtime=Runtime(compile=spec.compile if compile is None else compile),
        ppo=copy.deepcopy(ppo),
        adaptive_sampling=AdaptiveSamplingConfig() if row.adaptive_sampling else None,
        reward_shaping=RewardShapingConfig() if row.reward_shaping else None,
        num_envs=spec.num_envs, max_iterations=spec.max_iterations,
        termination_curriculum=copy.deepcopy(spec.termination_curriculum),
        policy_average=spec.policy_average,
    )
    cfg = dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    cfg = apply_overrides(cfg, settings) if settings else cfg
    from ams.task.rewards import check_terms

    check_terms(cfg.task.rewards)
    return cfg


def config_from_run(meta: dict, where: object, key: str = "train") -> TrainConfig:
    """The TrainConfig saved in a run's config.json; a section of the wrong shape is one
    clear error."""
    try:
        student = meta.get("kind") == "student" and key == "train"
        cfg = from_dict(TrainConfig, _migrated(meta[key], student))
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise AmsError(f"{where}/config.json: the {key!r} section is not a training config "
                       f"of this version ({type(exc).__name__}: {exc})") from None
    if not isinstance(cfg, TrainConfig):
        raise AmsError(f"{where}/config.json: the {key!r} section is not a training config")
    return cfg


# The settings of DAgger alone (a teacher never uses them).
DISTILL_FIELDS = ("distill_learning_rate", "distill_epochs", "distill_gradient_length",
                  "student_hidden_dims", "distill_final_lr_factor")

# Adaptive sampling's departures, as a run saved before each existed ran without it.
_ADAPTIVE_BEFORE = {"rank_within_source": False, "refail_share": None}
# Termination rules whose default is no longer "off", as a run saved before each ran.
_TERMINATIONS_BEFORE = {"end_effector_height_synthetic": None}


def _migrated(section: object, student: bool = False) -> object:
    """A config.json section of an earlier version in today's shape: ``compile`` and
    ``threads`` sat inside ``task`` before they moved to ``runtime``; a student distilled
    before the student's look-ahead existed observed none (its network's input says so)
    and one distilled before the student had its own size has its teacher's; a run saved
    before an adaptive-sampling departure or a termination rule's default existed resumes
    as it ran."""
    if not isinstance(section, dict):
        return section
    if student and "student_hidden_dims" not in section and isinstance(
            section.get("ppo"), dict) and "hidden_dims" in section["ppo"]:
        section = {**section, "student_hidden_dims": section["ppo"]["hidden_dims"]}
    sampling = section.get("adaptive_sampling")
    if isinstance(sampling, dict) and any(k not in sampling for k in _ADAPTIVE_BEFORE):
        section = {**section, "adaptive_sampling": {**_ADAPTIVE_BEFORE, **sampling}}
    task = section.get("task")
    if not isinstance(task, dict):
        return section
    rules = task.get("terminations")
    if isinstance(rules, dict) and any(k not in rules for k in _TERMINATIONS_BEFORE):
        task = {**task, "terminations": {**_TERMINATIONS_BEFORE, **rules}}
        section = {**section, "task": task}
    observations = task.get("observations")
    if student and isinstance(observations, dict) and \
            "student_future_steps" not in observations:
        task = {**task, "observations": {**observations, "student_future_steps": []}}
        section = {**section, "task": task}
    if "runtime" in section:
        return section
    knobs = {k: task[k] for k in ("compile", "threads") if k in task}
    return {**section, "runtime": knobs,
            "task": {k: v for k, v in task.items() if k not in knobs}}


def to_dict(cfg: Any) -> dict:
    """JSON-ready form of any nested config dataclass."""
    return dataclasses.asdict(cfg)


def from_dict(kind: type, data: object) -> object:
    """Rebuild a (nested) config dataclass from its ``to_dict`` form, for --resume."""
    import types
    import typing

    if dataclasses.is_dataclass(kind) and isinstance(data, dict):
        hints = typing.get_type_hints(kind)
        return kind(**{f.name: from_dict(hints[f.name], data[f.name])
                       for f in dataclasses.fields(kind) if f.name in data})
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if data is None:
            return None
        inner = [a for a in args if a is not type(None)]
        return from_dict(inner[0], data)
    if origin is tuple and isinstance(data, list | tuple):
        item = args[0] if args else object
        return tuple(from_dict(item, v) for v in data)
    return data


def apply_overrides(cfg: TrainConfig, assignments: list[str]) -> TrainConfig:
    """``KEY=VALUE`` settings on top of a resolved config (``ams train --set``).

    KEY is a dotted path into the config as ``config.json`` writes it (``ppo.init_std``,
    ``task.command.action_scale``); a list of named items is indexed by name
    (``task.rewards.body_pos.weight``), and an absent name set to a JSON object adds that
    item (``task.rewards.com_alignment={"weight": 1, "sigma": 0.001, "prior": true}``).
    VALUE is read as JSON (numbers, true/false, null,
    lists), otherwise as a plain string; it is never evaluated. The result goes through the
    same checks as a saved config, so a wrong key, type or choice is one clear error.
    """
    import json

    data = json.loads(json.dumps(to_dict(cfg)))  # the config.json form: lists, not tuples
    for assignment in assignments:
        key, sep, text = assignment.partition("=")
        if not sep or not key:
            raise AmsError(f"--set {assignment!r}: expected KEY=VALUE, e.g. ppo.init_std=0.3")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        node: object = data
        parent: Any = None  # the container of ``node`` and its key or index there
        slot: Any = None
        parts = key.split(".")
        for depth, part in enumerate(parts):
            where = ".".join(parts[:depth]) or "the config"
            if isinstance(node, list):
                named = [item for item in node if isinstance(item, dict)
                         and item.get("name") == part]
                if not named and depth == len(parts) - 1 and isinstance(value, dict):
                    node.append({"name": part})  # an absent named item set whole: added
                    named = node[-1:]
                if not named:
                    names = ", ".join(str(i.get("name")) for i in node if isinstance(i, dict))
                    raise AmsError(f"--set {key}: {where} has no item named {part!r} "
                                   f"(items: {names})")
                parent, slot, node = node, node.index(named[0]), named[0]
            elif isinstance(node, dict):
                if part not in node:
                    raise AmsError(f"--set {key}: {where} has no key {part!r} "
                                   f"(keys: {', '.join(node)})")
                parent, slot, node = node, part, node[part]
            elif node is None:
                raise AmsError(f"--set {key}: {where} is off (null) in this preset")
            else:
                raise AmsError(f"--set {key}: {where} is {node!r}, not a section")
        if isinstance(node, dict) and isinstance(value, dict):
            value = {**node, **value}
        if isinstance(node, dict | list) and not isinstance(value, dict | list | None):
            raise AmsError(f"--set {key}: is a section; set one of its keys (or null: off)")
        if isinstance(node, bool) != isinstance(value, bool) and node is not None:
            raise AmsError(f"--set {key}: expected {type(node).__name__}, got {text!r}")
        if isinstance(node, float) and isinstance(value, int):
            value = float(value)
        if node is not None and value is not None and type(value) is not type(node) and not (
                isinstance(node, list) and isinstance(value, list)):
            raise AmsError(f"--set {key}: expected {type(node).__name__}, got {text!r}")
        if value is None and not _optional(parts):
            raise AmsError(f"--set {key}: cannot be null (only optional sections can be off)")
        parent[slot] = value
    try:
        result = from_dict(TrainConfig, data)
    except (TypeError, ValueError) as exc:
        raise AmsError(f"--set: {exc}") from None
    assert isinstance(result, TrainConfig)
    return result


def _optional(parts: list[str]) -> bool:
    """Whether the TrainConfig field at ``parts`` (a --set key) may be None."""
    import types
    import typing

    kind: object = TrainConfig
    for part in parts:
        origin = typing.get_origin(kind)
        if origin in (typing.Union, types.UnionType):
            kind = next(a for a in typing.get_args(kind) if a is not type(None))
            origin = typing.get_origin(kind)
        if origin is tuple:  # a named item of a tuple of dataclasses
            kind = typing.get_args(kind)[0]
            continue
        kind = typing.get_type_hints(kind)[part]  # type: ignore[arg-type]
    return typing.get_origin(kind) in (typing.Union, types.UnionType) and type(None) in \
        typing.get_args(kind)
