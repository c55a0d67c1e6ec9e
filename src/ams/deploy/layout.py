"""The deployable observation, written once for the exporter, the file and the player.

The student sees ``history`` steps of proprioception (oldest first), then the reference
relative to the robot, then (where the run's config asks for them) the clip's next frames
and the base state a state estimator gives. Sizes are in the ONNX metadata
(``observation_layout``; the look-ahead terms also name their ``steps``) so a reader
rebuilds the vector without this code; ``ams play`` does exactly that.
"""

from __future__ import annotations

PROPRIOCEPTION = ("joint_pos_rel", "joint_vel", "base_ang_vel", "projected_gravity",
                  "last_action")
REFERENCE = ("ref_joint_pos", "ref_anchor_ori_6d", "ref_root_lin_vel_b", "ref_root_ang_vel_b")
# Per look-ahead step, sizes J, 3, 6 (task/observations.py: student_future).
FUTURE = ("ref_future_joint_pos", "ref_future_anchor_pos_ref", "ref_future_anchor_ori_6d")
# What only a state estimator measures (task/observations.py: base_state).
BASE_STATE = ("ref_anchor_pos_b", "base_lin_vel")


# Half-widths of the uniform noise a student may be distilled under
# (task.observations.student_noise scales them): BeyondMimic's policy-observation noise for
# what a robot measures (encoders, IMU, a state estimator's base state, the reference
# relative to the robot's own orientation); terms read from the clip alone get none.
MEASUREMENT_NOISE = {"joint_pos_rel": 0.01, "joint_vel": 0.5, "base_ang_vel": 0.2,
                     "projected_gravity": 0.05, "ref_anchor_ori_6d": 0.05,
                     "ref_future_anchor_ori_6d": 0.05, "ref_anchor_pos_b": 0.25,
                     "base_lin_vel": 0.5}


# A state estimator's error is not white: it wanders. Per base-state term, the stationary
# standard deviation and the time constant (s) of an Ornstein-Uhlenbeck error a student may
# be distilled under (task.observations.student_estimate_error scales the deviations), sized
# from our filter (deploy/estimator.py) beside MuJoCo's truth on ams play rollouts: its
# anchor off by 4 mm (synthetic) to 4-10 cm (MoCap, 3-6 s), its velocity by 0.003-0.08 m/s.
ESTIMATE_ERROR = {"ref_anchor_pos_b": (0.03, 2.0), "base_lin_vel": (0.05, 0.2)}


def estimate_error_columns(layout: list[dict]) -> tuple[list[int], list[float], list[float]]:
    """The observation entries of the base-state terms, with each entry's ESTIMATE_ERROR
    deviation and time constant."""
    columns: list[int] = []
    sigma: list[float] = []
    tau: list[float] = []
    start = 0
    for term in layout:
        size = term["size"] * term["history"]
        if term["name"] in ESTIMATE_ERROR:
            columns += range(start, start + size)
            sigma += [ESTIMATE_ERROR[term["name"]][0]] * size
            tau += [ESTIMATE_ERROR[term["name"]][1]] * size
        start += size
    return columns, sigma, tau


def noise_widths(layout: list[dict]) -> list[float]:
    """One noise half-width per entry of the observation vector (MEASUREMENT_NOISE)."""
    return [MEASUREMENT_NOISE.get(t["name"], 0.0)
            for t in layout for _ in range(t["size"] * t["history"])]


def term_sizes(num_joints: int) -> dict[str, int]:
    j = num_joints
    return {"joint_pos_rel": j, "joint_vel": j, "base_ang_vel": 3, "projected_gravity": 3,
            "last_action": j, "ref_joint_pos": j, "ref_anchor_ori_6d": 6,
            "ref_root_lin_vel_b": 3, "ref_root_ang_vel_b": 3, "ref_future_joint_pos": j,
            "ref_future_anchor_pos_ref": 3, "ref_future_anchor_ori_6d": 6,
            "ref_anchor_pos_b": 3, "base_lin_vel": 3}


def student_layout(num_joints: int, history: int, future_steps: tuple[int, ...] = (),
                   base_state: bool = False) -> list[dict]:
    """[{name, size, history}] in the order the vector is concatenated; a look-ahead term
    holds one block of ``size`` per entry of its ``steps``."""
    sizes = term_sizes(num_joints)
    layout = ([{"name": n, "size": sizes[n], "history": history} for n in PROPRIOCEPTION]
              + [{"name": n, "size": sizes[n], "history": 1} for n in REFERENCE])
    if future_steps:
        layout += [{"name": n, "size": sizes[n] * len(future_steps), "history": 1,
                    "steps": list(future_steps)} for n in FUTURE]
    if base_state:
        layout += [{"name": n, "size": sizes[n], "history": 1} for n in BASE_STATE]
    return layout


def future_steps(layout: list[dict]) -> tuple[int, ...]:
    """The look-ahead steps a layout's student reads; () for none."""
    return next((tuple(t["steps"]) for t in layout if t["name"] == FUTURE[0]), ())


def observes_base_state(layout: list[dict]) -> bool:
    return any(t["name"] == BASE_STATE[0] for t in layout)


def layout_size(layout: list[dict]) -> int:
    return sum(t["size"] * t["history"] for t in layout)
