"""A trained run → one self-contained ONNX file: normaliser and MLP inside, obs → actions,
and the metadata a deployment needs under the keys BeyondMimic and mjlab readers use."""

from __future__ import annotations

import io
import json
from pathlib import Path

import onnx
import torch

from ams.atomic import atomic_write
from ams.deploy.layout import layout_size, student_layout
from ams.errors import AmsError
from ams.evaluate.policy import Policy
from ams.evaluate.rollout import evaluation_task
from ams.learn.config import config_from_run
from ams.learn.rundir import RunDir
from ams.robot import load_robot
from ams.task.env import TrackingEnv
from ams.task.motions import standing_reference
from ams.task.spec import tracked_bodies

FORMAT_VERSION = 1


def _csv(values) -> str:
    return ",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in values)


def export_policy(run: Path, out: Path, teacher: bool = False,
                  checkpoint: str = "latest") -> dict:
    """Write ``out`` (.onnx) from ``run``'s student (or its teacher); returns the metadata."""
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
    graph = io.BytesIO()  # in memory: the file is written once, with its metadata
    torch.onnx.export(model, (example,), graph, input_names=["obs"],  # type: ignore[arg-type]
                      output_names=["actions"], dynamic_axes={"obs": {0: "batch"},
                                                              "actions": {0: "batch"}},
                      opset_version=18, dynamo=False)
    proto = onnx.load_from_string(graph.getvalue())
    layout = (student_layout(robot.num_dof, cfg.observations.history) if group == "student"
              else [{"name": "teacher", "size": int(example.shape[1]), "history": 1}])
    if layout_size(layout) != example.shape[1]:
        raise AmsError(f"{run}: observation of {example.shape[1]} values, the layout "
                       f"describes {layout_size(layout)}")
    bodies = tracked_bodies(robot)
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
    del proto.metadata_props[:]
    for key, value in data.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    with atomic_write(out) as handle:
        handle.write(proto.SerializeToString())
    return data

