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
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Sim2sim in MuJoCo from the ONNX file alone (onnxruntime, no torch): each clip from
    frame 0 with the paper's metrics, as ams eval reports them."""
    from ams.deploy.run import play_policy

    result = play_policy(policy, motion, out, split)
    if as_json:
        print(json.dumps(result))
        return
    for group, values in result["groups"].items():
        console.print(f"{group}: success {values['success_pct']:.0f} % of "
                      f"{values['motions']} clips, g-MPJPE {values['g_mpjpe_mm']:.0f} mm, "
                      f"MPJPE {values['mpjpe_mm']:.0f} mm")
