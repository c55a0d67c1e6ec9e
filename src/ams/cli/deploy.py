"""`ams export` and `ams play`: a trained run as one ONNX file, and sim2sim from it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ams.cli.common import console


def export(
    run: Annotated[Path, typer.Argument(help="Student run folder (or a teacher with "
                                             "--teacher).")],
    out: Annotated[Path, typer.Option("--out", help="The .onnx file to write.")],
    teacher: Annotated[bool, typer.Option(help="Export the teacher (of a student run, its "
                                               "teacher) instead.")] = False,
    checkpoint: Annotated[str, typer.Option(
        help="latest, best or an iteration number")] = "latest",
    motion: Annotated[Path | None, typer.Option(
        "--motion", help="A clip to embed: a time_step input and the reference's joints and "
                         "bodies at that frame as outputs (BeyondMimic's layout).")] = None,
) -> None:
    """One self-contained ONNX file (normaliser included, obs → actions) with the joint
    order, PD gains, default pose, action scale and observation layout as metadata."""
    import torch

    from ams.deploy.export import export_policy

    torch.set_num_threads(1)
    meta = export_policy(run, out, teacher, checkpoint, motion)
    console.print(f"wrote {out} ({meta['ams_kind']}, {meta['ams_robot']}, iteration "
                  f"{meta['ams_iteration']}, {len(meta['joint_names'].split(','))} joints)")


def play(
    policy: Annotated[Path, typer.Argument(help="An .onnx file written by ams export.")],
    motion: Annotated[Path, typer.Option("--motion", help="A clip (.npz) or a library.")],
    out: Annotated[Path | None, typer.Option("--out", help="Folder for play_metrics.json "
                                                           "and play_per_clip.csv.")] = None,
    split: Annotated[str | None, typer.Option(help="Only this split of a library.")] = None,
    estimator: Annotated[str, typer.Option(
        help="A base-state policy's estimator: perfect (MuJoCo's values) or kinematic (the "
             "IMU-and-legs filter a robot runs).")] = "perfect",
    latency_ms: Annotated[float, typer.Option(
        "--latency-ms", help="Command latency: each period's new PD targets act this late "
                             "(a multiple of the physics step, below the control period); "
                             "over DDS at least one step.")] = 0.0,
    start: Annotated[str, typer.Option(
        help="exact: each clip from its first state (the training's start); bridge: as "
             "ams deploy --auto-start on ams robot sim (damping, the move to the clip's "
             "first pose and the hold on the lowering band, then the policy), the "
             "controller and the robot sim on one simulated clock, no DDS; dds: the same as "
             "two real processes, ams robot sim and ams deploy --auto-start on loopback in "
             "real time (CycloneDDS: ams robot setup), their records under --out/dds.")
    ] = "exact",
    stiff_limits: Annotated[bool, typer.Option(
        help="The joints' stops as stiff as MuJoCo keeps stable at its step (the MJCF's "
             "are soft: a loaded ankle sinks 0.1 rad past), nearer a robot's.")] = False,
    domain: Annotated[int, typer.Option(help="With --start dds: the two processes' DDS "
                                             "domain.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Sim2sim in MuJoCo from the ONNX file alone (onnxruntime, no torch): each clip from
    frame 0 with the paper's metrics, as ams eval reports them."""
    from ams.deploy.run import play_policy

    result = play_policy(policy, motion, out, split, estimator, latency_ms, start,
                         stiff_limits, domain, progress=None if as_json else console.print)
    if as_json:
        print(json.dumps(result))
        return
    for group, values in result["groups"].items():
        console.print(f"{group}: success {values['success_pct']:.0f} % of "
                      f"{values['motions']} clips, g-MPJPE {values['g_mpjpe_mm']:.0f} mm, "
                      f"MPJPE {values['mpjpe_mm']:.0f} mm")


def deploy(
    policy: Annotated[Path, typer.Argument(help="An .onnx file written by ams export.")],
    motion: Annotated[Path, typer.Option("--motion", help="The clip to track (.npz).")],
    interface: Annotated[str, typer.Option(help="Network interface to the robot.")] = "lo",
    domain: Annotated[int, typer.Option(help="DDS domain (the real G1: 0; ams robot sim: "
                                             "1).")] = 1,
    motor_map: Annotated[str, typer.Option(
        help="g1-29 (the real G1) or contiguous (Unitree's 23-DoF MuJoCo model).")] = "g1-29",
    auto_start: Annotated[bool, typer.Option(
        help="Advance zero torque → damping → pose → policy by time, without keys.")] = False,
    watchdog: Annotated[float, typer.Option(help="Seconds without a valid state before "
                                                 "damping.")] = 0.1,
    log: Annotated[Path | None, typer.Option(help="Write the run's summary here (JSON).")] = None,
) -> None:
    """Drive a G1 (or ams robot sim) with an exported student: zero torque → damping → move
    to the clip's first pose → policy at 50 Hz → damping, with the safety checks."""
    from ams.bridge.controller import DeployConfig
    from ams.bridge.run import run_deploy
    from ams.motion.clip import load_clip

    clip = load_clip(motion)
    cfg = DeployConfig(domain=domain, interface=interface, motor_map=motor_map,
                       auto_start=auto_start, watchdog_s=watchdog, log=log)
    summary = run_deploy(policy, clip, cfg, progress=console.print)
    console.print(f"{summary['phase']}: {summary['frames_run']} frames, fault "
                  f"{summary['fault']}, {summary['crc_dropped']} bad CRCs, commands "
                  f"{summary['command_hz']:.1f} Hz, states {summary['state_hz']:.0f} Hz, "
                  f"loop p99 {summary['loop']['p99_ms']:.2f} ms, "
                  f"{summary['late_commands']} commands late (longest period "
                  f"{summary['command_period']['max_ms']:.0f} ms)")
