"""`ams teleop`: a video or a webcam driving the G1 through the student policy."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ams.cli.common import console


def teleop(
    policy: Annotated[Path, typer.Option("--policy", help="An exported student (.onnx), or a "
                                                          "student run folder.")],
    video: Annotated[Path | None, typer.Option("--video", help="A video file.")] = None,
    camera: Annotated[int | None, typer.Option("--camera", help="A camera index.")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="Folder for landmarks, reference clip, rollout, side-by-side MP4 and "
                      "latencies.")] = None,
    max_frames: Annotated[int | None, typer.Option(min=1, help="Stop after N frames.")] = None,
    width: Annotated[int | None, typer.Option(help="Scale frames to this width.")] = None,
    height: Annotated[int | None, typer.Option(help="... and this height.")] = None,
    side_by_side: Annotated[bool, typer.Option(
        help="Write side_by_side.mp4 (video frames beside the robot; after the run).")] = True,
    view: Annotated[bool, typer.Option("--view", help="Open the result in the browser "
                                                      "viewer (ams view OUT).")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Frames → 3D pose (MediaPipe) → streaming retargeting → the student stepping the G1 in
    MuJoCo at 50 Hz; a person leaving holds the standing pose."""
    from ams.teleop.run import run_teleop

    policy_file = policy
    if policy.is_dir():
        from ams.deploy.export import export_policy

        if out is None:
            raise typer.BadParameter("a run folder needs --out (its export goes there)")
        out.mkdir(parents=True, exist_ok=True)
        policy_file = out / "policy.onnx"
        export_policy(policy, policy_file, False, "best", None)
    summary = run_teleop(policy_file, video, camera, out, max_frames, width, height,
                         side_by_side, progress=console.print)
    if as_json:
        print(json.dumps(summary))
    else:
        f2a = summary["frame_to_action_ms"]
        console.print(f"{summary['frames']} frames at {summary['frames_per_s']:.1f} frames/s, "
                      f"frame to action p50 {f2a['p50']:.1f} ms, p99 {f2a['p99']:.1f} ms; "
                      f"{summary['policy_steps']} policy steps"
                      + (f"; results in {out}" if out else ""))
    if view and out is not None:
        from ams.cli.view import view as view_command

        view_command(out / "reference.npz")
