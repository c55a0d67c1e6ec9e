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
