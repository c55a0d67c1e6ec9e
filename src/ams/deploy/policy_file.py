"""An exported policy as a deployment sees it: the ONNX session and its metadata, checked
against the robot model it is about to drive. Needs onnxruntime and numpy, never torch."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ams.errors import AmsError

REQUIRED = ("joint_names", "joint_stiffness", "joint_damping", "default_joint_pos",
            "action_scale", "observation_names", "anchor_body_name", "body_names",
            "ams_robot", "ams_kind", "ams_control_period_s", "ams_action_offset",
            "ams_action_clip", "ams_observation_layout")


@dataclass
class PolicyFile:
    path: Path
    session: object  # onnxruntime.InferenceSession
    metadata: dict[str, str]
    joint_names: list[str]
    kp: np.ndarray
    kd: np.ndarray
    default_joint_pos: np.ndarray
    action_scale: np.ndarray
    body_names: list[str]
    anchor_body: str
    robot: str
    kind: str
    control_period_s: float
    action_offset: str
    action_clip: float
    layout: list[dict]

    def __call__(self, obs: np.ndarray, time_step: int = 0) -> np.ndarray:
        """(N, D) float32 observations → (N, J) actions. A file with an embedded reference
        (``ams export --motion``) also takes the frame; its actions do not depend on it."""
        feed = {"obs": obs.astype(np.float32)}
        if self.has_reference:
            feed["time_step"] = np.full((obs.shape[0], 1), time_step, dtype=np.float32)
        return self.session.run(None, feed)[0]  # type: ignore

    def act(self, obs: np.ndarray, reference_joints: np.ndarray,
            time_step: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(action, PD targets) for one robot: the action clipped as in training, the targets
        ``offset + scale · action`` with the offset the file names (the reference's joints
        of the frame being stepped to, or the default pose)."""
        action = np.clip(self(obs, time_step)[0].astype(np.float64), -self.action_clip,
                         self.action_clip)
        base = reference_joints if self.action_offset == "reference" else self.default_joint_pos
        return action, base + self.action_scale * action

    @property
    def has_reference(self) -> bool:
        return "ams_reference_clip" in self.metadata

    @property
    def history(self) -> int:
        return int(self.layout[0]["history"])


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split(",")])


def load_policy_file(path: str | Path) -> PolicyFile:
    """Open an exported policy; anything missing or malformed is one line naming the file."""
    import onnxruntime

    path = Path(path)
    try:
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise AmsError(f"{path}: not an ONNX policy ({type(exc).__name__}: "
                       f"{str(exc).splitlines()[0][:200]})") from None
    meta = dict(session.get_modelmeta().custom_metadata_map)
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise AmsError(f"{path}: not exported by ams export (metadata lacks "
                       f"{', '.join(missing)})")
    try:
        names = meta["joint_names"].split(",")
        policy = PolicyFile(
            path=path, session=session, metadata=meta, joint_names=names,
            kp=_floats(meta["joint_stiffness"]), kd=_floats(meta["joint_damping"]),
            default_joint_pos=_floats(meta["default_joint_pos"]),
            action_scale=_floats(meta["action_scale"]), body_names=meta["body_names"].split(","),
            anchor_body=meta["anchor_body_name"], robot=meta["ams_robot"],
            kind=meta["ams_kind"], control_period_s=float(meta["ams_control_period_s"]),
            action_offset=meta["ams_action_offset"], action_clip=float(meta["ams_action_clip"]),
            layout=json.loads(meta["ams_observation_layout"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise AmsError(f"{path}: malformed metadata ({type(exc).__name__}: {exc})") from None
    sizes = {len(policy.kp), len(policy.kd), len(policy.default_joint_pos),
             len(policy.action_scale)}
    if sizes != {len(names)}:
        raise AmsError(f"{path}: metadata lists {len(names)} joints but gains or scales of "
                       f"another length")
    return policy


def check_robot(policy: PolicyFile, robot_name: str, joint_names: list[str],
                body_names: list[str]) -> None:
    """Refuse a policy made for another robot variant or joint order (one line)."""
    if policy.robot != robot_name:
        raise AmsError(f"{policy.path}: made for {policy.robot}, the model is {robot_name}")
    if policy.joint_names != joint_names:
        first = next(i for i, (a, b) in enumerate(zip(policy.joint_names, joint_names,
                                                      strict=False)) if a != b) \
            if len(policy.joint_names) == len(joint_names) else None
        where = (f"joint {first}: {policy.joint_names[first]} vs {joint_names[first]}"
                 if first is not None else
                 f"{len(policy.joint_names)} joints vs {len(joint_names)}")
        raise AmsError(f"{policy.path}: joint order differs from the model's ({where})")
    absent = [b for b in (*policy.body_names, policy.anchor_body) if b not in body_names]
    if absent:
        raise AmsError(f"{policy.path}: bodies {', '.join(absent)} are not in the model")
