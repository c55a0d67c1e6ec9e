"""The `ams` command: one sub-command per stage, one module per stage in this package.
Nothing else imports it."""

from __future__ import annotations

import sys

import typer

from ams.cli import bench, deploy, evaluate, learn, motion, retarget, robot, synth, teleop, view
from ams.cli.common import app
from ams.errors import AmsError

# The stages in the order of the data flow (as `ams --help` lists them); `ams motion`,
# `ams robot` and `ams bench` are groups whose modules register their own commands.
for command in (robot.fetch, learn.train, learn.distill, evaluate.eval_command,
                evaluate.table, evaluate.ablate, evaluate.demo, synth.synth, retarget.retarget,
                deploy.export, deploy.play, deploy.deploy, teleop.teleop, view.view, view.render):
    app.command(name="eval" if command is evaluate.eval_command else None)(command)
GROUPS = (bench, motion)  # their commands register themselves when imported


def main() -> None:
    """Entry point: user errors (bad options, bad files) become one line on stderr and
    exit code 2; no traceback."""
    from typer.exceptions import TyperException  # typer vendors click: its UsageError & co

    try:
        code = app(standalone_mode=False)
    except TyperException as exc:  # bad or missing options, out-of-range values
        ctx = getattr(exc, "ctx", None)
        context = f"{ctx.command_path}: " if ctx is not None else ""
        message = " ".join(exc.format_message().split())
        if message:
            print(f"error: {context}{message}", file=sys.stderr)
        sys.exit(2)
    except typer.Abort:
        print("error: interrupted", file=sys.stderr)
        sys.exit(130)
    except AmsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except OSError as exc:  # a path that is a folder, unreadable, on a full disk, ...
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}".lstrip(": "),
              file=sys.stderr)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)
