"""`ams bench sim|train`: the task step and the training loop against bare physics."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ams.cli.common import (
    RobotOpt,
    bench_app,
    console,
)
from ams.robot.g1 import DEFAULT_ROBOT


@bench_app.command("sim")
def bench_sim_command(
    robot: RobotOpt = DEFAULT_ROBOT,
    num_envs: Annotated[int, typer.Option(help="Parallel environments.")] = 64,
    seconds: Annotated[float, typer.Option(help="Wall-clock budget, split between sides.")]
    = 10.0,
    threads: Annotated[int | None, typer.Option(help="Physics threads (default: all cores).")]
    = None,
    compile_task: Annotated[bool, typer.Option(
        "--compile/--no-compile", help="Fuse the task maths with torch.compile, as training "
        "does (the one-off compile is timed apart).")] = True,
    backend: Annotated[str, typer.Option(
        help="cpu (MuJoCo's C engine) or warp (MuJoCo Warp; both sides use it)")] = "cpu",
    device: Annotated[str, typer.Option(
        help="cpu or cuda[:K] (with --backend warp): where both sides run")] = "cpu",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Task env-steps/s (physics + observations + rewards) against bare physics x4."""
    from ams.task.bench import bench_sim

    result = bench_sim(robot, num_envs, seconds, threads, compile_task=compile_task,
                       backend_kind=backend, device=device)
    if as_json:
        print(json.dumps(result))
        return
    console.print(f"task {result['task_env_steps_per_s']:.0f} env-steps/s, physics "
                  f"{result['physics_env_steps_per_s']:.0f} env-steps/s, ratio "
                  f"{result['ratio']:.2f} ({result['num_envs']} envs, "
                  f"{result['threads']} threads); "
                  f"a tiny torch op takes {result['warm_op_us']:.0f} µs back to back, "
                  f"{result['op_after_physics_us']:.0f} µs right after the physics")


@bench_app.command("train")
def bench_train_command(
    motions: Annotated[Path | None, typer.Option(
        help="Library whose train split is trained on (default: a standing clip).")] = None,
    num_envs: Annotated[int | None, typer.Option(
        help="Parallel environments (default: the laptop budget's).", min=1)] = None,
    rounds: Annotated[int, typer.Option(help="Timed iterations.", min=1)] = 10,
    warmup: Annotated[int, typer.Option(help="Untimed iterations first.", min=0)] = 3,
    compile_task: Annotated[bool, typer.Option(
        "--compile/--no-compile", help="torch.compile the task maths, as training does.")]
    = True,
    mixed_precision: Annotated[bool | None, typer.Option(
        "--mixed-precision/--no-mixed-precision",
        help="The PPO update in bfloat16 or float32 (default: the laptop budget's).")] = None,
    settings: Annotated[list[str] | None, typer.Option(
        "--set", help="KEY=VALUE on top of the laptop budget, as `ams train --set` "
        "(e.g. ppo.symmetry=loss, ppo.num_learning_epochs=3).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """End-to-end training env-steps/s (collection + update) against bare physics."""
    from ams.learn.bench import bench_train

    result = bench_train(motions, num_envs, rounds, warmup, compile_task=compile_task,
                         mixed_precision=mixed_precision, settings=settings)
    if as_json:
        print(json.dumps(result))
        return
    shares = ", ".join(f"{k} {v:.0%}" for k, v in result["shares"].items())
    console.print(f"training {result['train_env_steps_per_s']:.0f} env-steps/s, bare physics "
                  f"{result['physics_env_steps_per_s']:.0f} env-steps/s, ratio "
                  f"{result['ratio']:.2f} (goal {result['goal_ratio']}); an iteration "
                  f"{result['iteration_s']:.2f} s: {shares} (the policy's value estimate "
                  f"{result['policy_beside_physics_share']:.0%} beside the physics, inside "
                  f"its share); physics in the loop "
                  f"x{result['physics_in_loop_factor']:.2f} the same physics bare (ratio "
                  f"{result['ratio_held_targets']:.2f} against bare physics with the PD "
                  f"targets held, the rollout's physics x{result['replayed_to_held_factor']:.2f}"
                  f" that)")


@bench_app.command("deploy")
def bench_deploy_command(
    policy: Annotated[Path, typer.Argument(help="An .onnx file written by ams export.")],
    motion: Annotated[Path | None, typer.Option(
        "--motion", help="Clip to track (default: standing for --seconds).")] = None,
    seconds: Annotated[float, typer.Option(help="Standing clip length.", min=1.0)] = 10.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Controller loop latency and command/state rates on loopback against ams robot sim."""
    from ams.bridge.bench import bench_deploy
    from ams.motion.clip import load_clip

    result = bench_deploy(policy, load_clip(motion) if motion else None, seconds)
    if as_json:
        print(json.dumps(result))
        return
    loop, inference = result["loop"], result["inference"]
    console.print(f"loop p50 {loop['p50_ms']:.2f} ms, p99 {loop['p99_ms']:.2f} ms (policy "
                  f"inference alone p50 {inference['p50_ms']:.2f} ms, ratio "
                  f"{result['loop_over_inference_p50']:.1f}); state age p50 "
                  f"{result['state_age']['p50_ms']:.2f} ms; commands "
                  f"{result['command_hz']:.1f} Hz of {result['command_target_hz']:.0f} "
                  f"({result['command_ratio']:.2f}), states {result['state_hz']:.0f} Hz of "
                  f"{result['state_target_hz']:.0f} ({result['state_ratio']:.2f})")


@bench_app.command("teleop")
def bench_teleop_command(
    policy: Annotated[Path, typer.Argument(help="An exported student (.onnx).")],
    video: Annotated[Path | None, typer.Option(
        help="A recording (default: OpenCV's vtest.avi street scene).")] = None,
    frames: Annotated[int, typer.Option(min=10, help="Frames to run.")] = 300,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Teleoperation frames/s and frame-to-action latency at 640×480 against the pose
    estimator alone on the same frames."""
    from ams.teleop.bench import bench_teleop

    result = bench_teleop(policy, video, frames)
    if as_json:
        print(json.dumps(result))
        return
    f2a = result["frame_to_action_ms"]
    console.print(f"{result['frames_per_s']:.1f} frames/s (estimator alone "
                  f"{result['estimator_frames_per_s']:.1f}, ratio "
                  f"{result['ratio_to_estimator']:.2f}; target {result['target_frames_per_s']:.0f}"
                  f"), frame to action p50 {f2a['p50']:.1f} ms, p99 {f2a['p99']:.1f} ms "
                  f"(target p99 {result['target_p99_ms']:.0f}); {result['frames']} frames, "
                  f"{result['frames_with_a_person']} with a person")
