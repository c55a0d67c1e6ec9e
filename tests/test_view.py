"""`ams view`: what each kind of path shows, and the page itself in a real headless
Chromium (Debian's, driven by Playwright): connection, meshes, timeline, clip picker."""

from __future__ import annotations

import json
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from ams.errors import AmsError
from ams.motion.library import Library
from ams.robot.kinematics import forward_kinematics
from ams.task.motions import standing_reference
from ams.task.spec import tracked_bodies
from tests.conftest import run_ams


@pytest.fixture(scope="module")
def view_library(tmp_path_factory, g1_23) -> Path:
    """One synthetic balance clip (Algorithm 1) and a standing clip."""
    from ams.synth.generate import run_synth

    root = tmp_path_factory.mktemp("view") / "lib"
    run_synth(root, 1, g1_23.name, seed=0)
    library = Library.open(root)
    library.add(standing_reference(g1_23, 1.0))
    library.save()
    return root


@pytest.fixture(scope="module")
def view_evaluation(view_library, tmp_path_factory) -> tuple[Path, Path]:
    """A one-iteration teacher and its evaluation with saved rollouts."""
    from ams.evaluate.run import evaluate_policy
    from ams.learn import session

    base = tmp_path_factory.mktemp("view_eval")
    run = base / "run"
    session.new_teacher("ams", view_library, run, num_envs=4, max_iterations=1,
                        compile=False).train()
    evaluate_policy(run, view_library, base / "eval", save_rollouts=True)
    return base / "eval", run


def test_each_kind_of_path_becomes_clips_to_play(view_library, view_evaluation, g1_23):
    from ams.view.content import load_content

    library = Library.open(view_library)
    synthetic = next(n for n, e in library.entries.items() if e.source == "synthetic")
    clip = load_content(view_library / f"{synthetic}.npz")
    assert clip.kind == "clip" and clip.tracks[0].frames == library.entries[synthetic].frames
    tracks = load_content(view_library).tracks
    assert sorted(t.name for t in tracks) == sorted(library.entries)
    balance = next(t for t in tracks if t.name == synthetic)
    # The synthetic clip stands on one foot at its hold: the support region is that sole.
    assert (balance.ref_contacts.sum(axis=1) == 1).any()
    assert np.isfinite(balance.com_ground).all() and balance.support_corners.shape[1:] == (2, 4, 2)

    evaluation, run = view_evaluation
    shown = load_content(evaluation)
    assert shown.kind == "evaluation" and all(t.qpos is not None for t in shown.tracks)
    for track in shown.tracks:
        assert np.allclose(track.qpos[0], track.ref_qpos[0])  # reset onto the reference
        with np.load(evaluation / "rollouts" / f"{track.name}.npz") as data:
            body_pos = data["body_pos"]
        # The recorded state is the one the metrics judged: its kinematics give the
        # rollout's body positions.
        q = track.qpos[1:]
        kin = forward_kinematics(g1_23, q[:, :3], q[:, 3:7], q[:, g1_23.qpos_adr])
        bodies = [g1_23.body_index(b) for b in tracked_bodies(g1_23)]
        assert np.abs(kin.body_pos[:, bodies] - body_pos).max() < 1e-4
        assert track.error_mm.shape == (track.frames,) and track.error_mm[-1] > 0
    assert load_content(run).kind == "run"


def test_a_path_that_is_none_of_them_is_one_line(tmp_path):
    from ams.view.content import load_content

    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(AmsError, match="notes.txt: not a clip"):
        load_content(text)
    result = run_ams("view", tmp_path / "missing")
    assert result.returncode == 2 and "no such file" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_a_run_folder_refreshes_its_curves_while_it_trains(view_evaluation):
    from ams.view.app import ViewerApp
    from ams.view.content import load_content

    _, run = view_evaluation
    app = ViewerApp(load_content(run), port=_free_port())
    try:
        logged = [json.loads(line)["iteration"] for line in
                  (run / "metrics.jsonl").read_text().splitlines()]
        assert app.curve_plots["Reward/total"].data[0].tolist() == logged
        with open(run / "metrics.jsonl", "a") as handle:
            for it in (7, 8):
                handle.write(json.dumps({"iteration": it, "Reward/total": 0.5}) + "\n")
            handle.write('{"iteration": 9, "Rew')  # a line the trainer is still writing
        app.refresh_run()
        assert app.curve_plots["Reward/total"].data[0].tolist() == [*logged, 7, 8]
    finally:
        app.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]


def _wait(condition, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError("the page did not get there in time")
        time.sleep(0.05)


def _shot(page) -> np.ndarray:
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(page.screenshot())).convert("L"), dtype=float)


@pytest.mark.slow
def test_the_page_in_a_real_browser(view_library, view_evaluation):
    from playwright.sync_api import sync_playwright

    from ams.view.app import ViewerApp
    from ams.view.content import load_content

    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is part of `make test`'s set-up (make browser)"
    evaluation, _ = view_evaluation
    app = ViewerApp(load_content(evaluation), port=_free_port())
    port = app.server.get_port()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(f"http://127.0.0.1:{port}")
            _wait(lambda: len(app.server.get_clients()) == 1)
            page.get_by_role("slider").nth(1).wait_for()
            # Every robot body with a mesh is in the scene, and so is its reference ghost.
            nodes = app.scene_nodes()
            model = app.scene.robot.model
            meshed = {model.body(model.geom_bodyid[g]).name for g in range(model.ngeom)
                      if model.geom_rgba[g, 3] > 0 and model.geom_bodyid[g] > 0}
            assert {"pelvis", "torso_link", "left_ankle_roll_link"} <= meshed
            for body in meshed:
                assert any(n.startswith(f"/bodies/{body}/") for n in nodes), body
                assert any(n.startswith(f"/bodies/reference/{body}/") for n in nodes), body
            time.sleep(1.0)
            first = _shot(page)
            assert first.std() > 5.0  # not a blank page

            # The frame slider, moved in the browser, moves the robot.
            track = app.content.tracks[app.track_index]
            pose = app.scene.data.xpos.copy()
            slider = page.get_by_role("slider").nth(1)
            slider.focus()
            slider.press("End")
            _wait(lambda: app.frame == track.frames - 1)
            assert np.abs(app.scene.data.xpos - pose).max() > 0.01
            time.sleep(1.0)
            assert np.abs(_shot(page) - first).mean() > 0.5  # the picture changed

            # The clip picker switches clips, from the first frame.
            page.get_by_role("combobox").click()
            other = app.labels[1 - app.track_index]
            page.get_by_role("option", name=other).click()
            _wait(lambda: app.labels[app.track_index] == other and app.frame == 0)

            # Play runs the timeline.
            page.get_by_role("button", name="play").click()
            _wait(lambda: app.frame > 5)
            browser.close()
    finally:
        app.close()


@pytest.mark.slow
def test_render_writes_a_video_of_the_rollout_beside_its_ghost(view_evaluation, tmp_path):
    import av

    from ams.view.content import load_content
    from ams.view.render import render_video

    evaluation, _ = view_evaluation
    out = render_video(load_content(evaluation), tmp_path / "clip.mp4", width=96, height=64,
                       fps=20.0, seconds=0.5)
    with av.open(str(out)) as container:
        frames = [f.to_ndarray(format="gray").astype(float) for f in container.decode(video=0)]
    assert len(frames) == 11 and frames[0].shape == (64, 96)
    assert frames[0].std() > 5.0  # the robot on the floor, not a blank frame
    assert np.abs(frames[-1] - frames[0]).mean() > 0.2  # it moves
    result = run_ams("render", evaluation, "--out", tmp_path / "x.mp4", "--clip", "nope")
    assert result.returncode == 2 and "no clip 'nope'" in result.stderr
    assert not (tmp_path / "x.mp4").exists()
