"""A trained run → one self-contained ONNX file: normaliser and MLP inside, obs → actions,
and the metadata a deployment needs under the keys BeyondMimic and mjlab readers use.

With a clip (``--motion``) the file also carries that reference, as BeyondMimic's and
mjlab's motion exporters do: a second input ``time_step`` (1, 1) selects the frame (clamped
to the last), and six more outputs give the reference's joint positions and velocities and
its tracked bodies' world poses and velocities at that frame, so a controller needs
nothing but the file to know what to track.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import onnx
import torch

from ams.atomic import atomic_write
from ams.deploy.layout import layout_size, student_layout
from ams.errors import AmsError
from ams.evaluate.policy import Policy
from ams.evaluate.rollout import evaluation_task
from ams.learn.config import config_from_run
from ams.learn.rundir import RunDir
from ams.motion.clip import Clip, load_clip
from ams.robot import load_robot
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference
from ams.task.spec import tracked_bodies

FORMAT_VERSION = 1


def _csv(values) -> str:
    return ",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in values)


REFERENCE_OUTPUTS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w",
                     "body_ang_vel_w")


class WithReference(torch.nn.Module):
    """The policy and one clip's reference frames, indexed by ``time_step``."""

    def __init__(self, policy: torch.nn.Module, clip: Clip, bodies: list[str]):
        super().__init__()
        self.policy = policy
        index = [clip.body_names.index(b) for b in bodies]
        for name in REFERENCE_OUTPUTS:
            values = getattr(clip, name)
            values = values if name.startswith("joint") else values[:, index]
            self.register_buffer(name, torch.as_tensor(np.ascontiguousarray(values),
                                                       dtype=torch.float32))
        self.last = clip.frames - 1

    def forward(self, obs: torch.Tensor, time_step: torch.Tensor
                ) -> tuple[torch.Tensor, ...]:
        t = time_step.long().squeeze(-1).clamp(0, self.last)
        return (self.policy(obs), *(getattr(self, n)[t] for n in REFERENCE_OUTPUTS))


def _reference_clip(path: Path, robot_name: str, joint_names: list[str],
                    control_period_s: float) -> Clip:
    from ams.motion.validate import check_clip

    clip = load_clip(path)
    problems = check_clip(clip)
    if problems:
        raise AmsError(f"{path}: {problems[0]}")
    if clip.robot != robot_name or clip.joint_names != joint_names:
        raise AmsError(f"{path}: a clip of {clip.robot} ({len(clip.joint_names)} joints), "
                       f"the policy drives {robot_name} ({len(joint_names)} joints)")
    if abs(clip.fps * control_period_s - 1.0) > 1e-6:
        raise AmsError(f"{path}: {clip.fps:g} fps, the policy runs at "
                       f"{1 / control_period_s:g} Hz")
    return clip


def export_policy(run: Path, out: Path, teacher: bool = False,
                  checkpoint: str = "latest", motion: Path | None = None) -> dict:
    """Write ``out`` (.onnx) from ``run``'s student (or its teacher); returns the metadata.
    ``motion``: a clip to embed with a ``time_step`` input (see the module's docstring)."""
    meta = RunDir(run).read_config()
    kind = meta.get("kind")
    if teacher and kind == "student":
        run = Path(meta["teacher_run"])
        meta = RunDir(run).read_config()
    elif not teacher and kind != "student":
        raise AmsError(f"{run}: a {kind} run; export its student (ams distill) or pass "
                       "--teacher")
    cfg = config_from_run(meta, run).task
    robot = load_robot(cfg.robot)
    env = TrackingEnv(evaluation_task(cfg, False), robot, [standing_reference(robot, 0.2)], 1)
    obs = env.reset()
    policy = Policy(run, obs, env.num_actions, checkpoint)
    env.close()
    group = policy.group
    example = obs[group][:1].float()
    model = policy.model.as_onnx().to("cpu").eval()
    out = Path(out)
    if out.suffix != ".onnx":
        raise AmsError(f"--out {out}: the file must end in .onnx")
    bodies = tracked_bodies(robot)
    graph = io.BytesIO()  # in memory: the file is written once, with its metadata
    if motion is None:
        torch.onnx.export(model, (example,), graph,  # type: ignore[arg-type]
                          input_names=["obs"], output_names=["actions"],
                          dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
                          opset_version=18, dynamo=False)
        clip = None
    else:
        clip = _reference_clip(Path(motion), robot.name, robot.joint_names, env.step_dt)
        torch.onnx.export(WithReference(model, clip, bodies).eval(),
                          (example, torch.zeros(1, 1)), graph,  # type: ignore[arg-type]
                          input_names=["obs", "time_step"],
                          output_names=["actions", *REFERENCE_OUTPUTS],
                          opset_version=18, dynamo=False)
    proto = onnx.load_from_string(graph.getvalue())
    o = cfg.observations
    layout = (student_layout(robot.num_dof, o.history, o.student_future_steps,
                             o.student_base_state) if group == "student"
              else [{"name": "teacher", "size": int(example.shape[1]), "history": 1}])
    if layout_size(layout) != example.shape[1]:
        raise AmsError(f"{run}: observation of {example.shape[1]} values, the layout "
                       f"describes {layout_size(layout)}")
    scale = cfg.command.action_scale * robot.effort_limit / robot.kp
    data = {
        "joint_names": _csv(robot.joint_names),
        "joint_stiffness": _csv(robot.kp.tolist()),
        "joint_damping": _csv(robot.kd.tolist()),
        "default_joint_pos": _csv(robot.default_joint_pos.tolist()),
        "action_scale": _csv(scale.tolist()),
        "observation_names": _csv(t["name"] for t in layout),
        "observation_history_lengths": _csv(t["history"] for t in layout),
        "anchor_body_name": cfg.command.anchor_body,
        "body_names": _csv(bodies),
        "ams_format": str(FORMAT_VERSION),
        "ams_kind": group,
        "ams_robot": robot.name,
        "ams_control_period_s": f"{env.step_dt:.6g}",
        "ams_physics_timestep_s": f"{robot.model.opt.timestep:.6g}",
        "ams_action_offset": cfg.command.action_offset,
        "ams_action_clip": f"{cfg.command.action_clip:.6g}",
        "ams_observation_layout": json.dumps(layout),
        "ams_history_order": "step-major: proprioception terms of one step, oldest first",
        "ams_iteration": str(policy.iteration),
        "ams_run": str(Path(run).resolve()),
    }
    if clip is not None:
        data["ams_reference_clip"] = clip.name
        data["ams_reference_frames"] = str(clip.frames)
    del proto.metadata_props[:]
    for key, value in data.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    with atomic_write(out) as handle:
        handle.write(proto.SerializeToString())
    return data

