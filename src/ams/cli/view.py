"""`ams view`: clips, libraries, evaluations and runs in the browser."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from ams.cli.common import console


def view(
    path: Annotated[Path, typer.Argument(help="A clip (.npz), a library, an evaluation "
                                              "folder (`ams eval --save-rollouts`) or a run "
                                              "folder.")],
    port: Annotated[int, typer.Option(help="Port of the page.")] = 8080,
    host: Annotated[str, typer.Option(help="Address to serve on (0.0.0.0: the network).")
                    ] = "127.0.0.1",
) -> None:
    """The G1's meshes in the browser: a clip picker, a timeline, the reference as a ghost
    beside the policy's rollout, tracking error and contacts per frame, CoM and support
    region, and a run's training curves (refreshed while it trains)."""
    from ams.view.app import ViewerApp
    from ams.view.content import load_content

    content = load_content(path)
    app = ViewerApp(content, host=host, port=port)
    console.print(f"ams view: {content.kind} {path} ({len(content.tracks)} clips) at "
                  f"http://{host}:{port} · Ctrl-C stops", soft_wrap=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()


def render(
    path: Annotated[Path, typer.Argument(help="What `ams view` takes: a clip, a library, an "
                                              "evaluation folder or a run folder.")],
    out: Annotated[Path, typer.Option("--out", help="The MP4 file to write.")],
    clip: Annotated[str | None, typer.Option(help="Which clip (default: the first, a "
                                                  "rollout where there is one).")] = None,
    seconds: Annotated[float | None, typer.Option(help="Render only the first SECONDS.")
                       ] = None,
    width: Annotated[int, typer.Option(help="Pixels.")] = 640,
    height: Annotated[int, typer.Option(help="Pixels.")] = 480,
    fps: Annotated[float, typer.Option(help="Video frame rate.")] = 30.0,
) -> None:
    """The viewer's scene rendered offscreen by MuJoCo (EGL or OSMesa) into an MP4: the
    policy's robot beside its reference ghost, the camera following the pelvis."""
    from ams.view.content import load_content
    from ams.view.render import render_video

    written = render_video(load_content(path), out, clip, width, height, fps, seconds)
    console.print(f"ams render: {written}", soft_wrap=True)
