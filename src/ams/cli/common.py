"""What every `ams` sub-command shares: the Typer apps, consoles and options."""

from __future__ import annotations

import math
import warnings
from typing import Annotated

import typer
from rich.console import Console

from ams.errors import AmsError

APP_HELP = "The `ams` command: one sub-command per stage."
app = typer.Typer(help=APP_HELP, no_args_is_help=True, pretty_exceptions_enable=False,
                  add_completion=False)
robot_app = typer.Typer(help="Inspect the G1 robot variants.", no_args_is_help=True)
motion_app = typer.Typer(help="Import, list and check motion clips and libraries.",
                         no_args_is_help=True)
app.add_typer(robot_app, name="robot")
bench_app = typer.Typer(help="Benchmarks of hot paths, each a ratio against a baseline "
                        "measured in the same run.", no_args_is_help=True)
app.add_typer(motion_app, name="motion")
app.add_typer(bench_app, name="bench")

console = Console()
err = Console(stderr=True)

RobotOpt = Annotated[str, typer.Option("--robot", help="g1_23dof (paper default) or g1_29dof")]



def positive(option: str, value: float) -> None:
    """Options that must be finite positive numbers (nan and inf pass typer's ranges)."""
    if not (math.isfinite(value) and value > 0):
        raise AmsError(f"{option} must be a positive number, got {value}")


def report_warnings(caught: list[warnings.WarningMessage]) -> None:
    for item in caught:
        err.print(f"warning: {item.message}", highlight=False, soft_wrap=True)



IterOpt = Annotated[int | None, typer.Option("--max-iterations", min=0,
                                             help="Stop at this iteration.")]
TimeOpt = Annotated[float | None, typer.Option(
    "--time-limit", min=0.0,
    help="Stop after MIN minutes of training (a resumed run counts those it already did).")]
EnvsOpt = Annotated[int | None, typer.Option("--num-envs", min=1, help="Parallel environments.")]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed.")]
SaveOpt = Annotated[int | None, typer.Option(
    "--save-interval", min=1, help="Iterations between checkpoints (also one every 5 min).")]
BackendOpt = Annotated[str | None, typer.Option(
    "--backend", help="Simulator: cpu (MuJoCo's C engine, the default) or warp (MuJoCo "
    "Warp: needs the [gpu] extra).")]
DeviceOpt = Annotated[str | None, typer.Option(
    "--device", help="cpu (the default) or cuda[:K]: where the simulator's state, the "
    "task maths and the networks live (cuda needs --backend warp).")]


def runtime_settings(backend: str | None, device: str | None) -> list[str]:
    """--backend and --device as the run's ``--set`` entries (config.json's runtime)."""
    return ([f"runtime.backend={backend}"] if backend else []) + \
        ([f"runtime.device={device}"] if device else [])


CompileOpt = Annotated[bool | None, typer.Option(
    "--compile/--no-compile", help="torch.compile the task maths (default: the budget's "
    "choice, on; a one-off ~20-60 s that very short runs may skip).")]


