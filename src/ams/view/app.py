"""The `ams view` page: a viser server showing the G1's meshes (mjviser) for a `Content`,
with a clip picker, a timeline, per-frame plots, the CoM ground point and support region,
and for a run folder its training curves, refreshed while it trains."""

from __future__ import annotations

import threading
import time

import numpy as np
import viser
import viser.uplot as uplot
from mjviser import ViserMujocoScene
from scipy.spatial import ConvexHull, QhullError

from ams.learn.curves import RUN_CURVES, read_rows, sampling_series, series
from ams.robot.g1 import DEFAULT_ROBOT
from ams.view.content import Content, Track
from ams.view.scene import GhostScene

FRAME_RATE_HZ = 30.0  # how often the playing timeline redraws
RUN_REFRESH_S = 5.0  # how often a run folder's curves are read again
COM_RGB = (230, 40, 40)
SUPPORT_RGB = (40, 170, 60)


def support_outline(corners: np.ndarray, down: np.ndarray) -> np.ndarray:
    """(S, 2, 2) floor segments around the hull of the soles in contact (corners (2, 4, 2),
    down (2,) bool); none when no foot is down."""
    points = corners[np.asarray(down, dtype=bool)].reshape(-1, 2)
    if len(points) == 0:
        return np.zeros((0, 2, 2))
    try:
        ring = points[ConvexHull(points).vertices]
    except QhullError:  # degenerate (a foot seen edge-on): the points in order
        ring = points
    return np.stack([ring, np.roll(ring, -1, axis=0)], axis=1)


class ViewerApp:
    """One page per `Content`. ``show(track, frame)`` is what every control ends in."""

    def __init__(self, content: Content, host: str = "127.0.0.1", port: int = 8080):
        if not content.tracks and content.run is None:
            raise ValueError(f"{content.path}: nothing to show")
        self.content = content
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(dark_mode=False, control_width="large")
        robot = content.tracks[0].robot if content.tracks else DEFAULT_ROBOT
        self.ghost = any(t.qpos is not None for t in content.tracks)
        self.scene = GhostScene(robot, ghost=self.ghost)
        self.mj = ViserMujocoScene(self.server, self.scene.model, num_envs=1)
        # The scene follows the pelvis (mjviser's tracking): look at it from the front left.
        self.server.initial_camera.position = (2.2, -2.2, 0.5)
        self.server.initial_camera.look_at = (0.0, 0.0, -0.2)
        self.track_index, self.frame = 0, 0
        self.playing = False
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._build_gui()
        if content.tracks:
            self.select(0)
        self._threads = [threading.Thread(target=self._play_loop, daemon=True)]
        if content.run is not None:
            self._threads.append(threading.Thread(target=self._refresh_loop, daemon=True))
        for thread in self._threads:
            thread.start()

    # -- the page ------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui, content = self.server.gui, self.content
        gui.add_markdown(f"**ams view** · {content.kind} `{content.path.name}` · "
                         f"{len(content.tracks)} clips" +
                         ("".join(f"\n\n{note}" for note in content.notes)))
        self.labels = [t.label for t in content.tracks]
        if content.tracks:
            self.clip = gui.add_dropdown("clip", self.labels, initial_value=self.labels[0])
            self.clip.on_update(lambda _: self.select(self.labels.index(self.clip.value)))
            self.play_button = gui.add_button("play")
            self.play_button.on_click(lambda _: self.toggle_play())
            self.speed = gui.add_slider("speed", 0.1, 4.0, 0.1, 1.0)
            self.slider = gui.add_slider("frame", 0, 1, 1, 0)
            self.slider.on_update(lambda _: self.show(self.track_index, int(self.slider.value)))
            self.show_ghost = gui.add_checkbox("reference ghost", True, visible=self.ghost)
            self.show_ghost.on_update(lambda _: self.show(self.track_index, self.frame))
            self.show_support = gui.add_checkbox("CoM and support region", True)
            self.show_support.on_update(lambda _: self.show(self.track_index, self.frame))
            self.status = gui.add_markdown("")
            self.error_plot: viser.GuiUplotHandle | None = None
            self.contact_plot: viser.GuiUplotHandle | None = None
        if content.run is not None:
            self.training = gui.add_folder("training (refreshes while it runs)")
            with self.training:
                self.curve_plots = {
                    key: gui.add_uplot((np.zeros(2), np.zeros(2)), _series_named([title]),
                                       title=f"{title} vs iteration", aspect=2.0, scales=PLAIN_X)
                    for key, title in RUN_CURVES.items()}
            self.sampling_plot: viser.GuiUplotHandle | None = None
            self.refresh_run()

    def select(self, index: int) -> None:
        """Show clip ``index`` from its first frame, with its plots."""
        with self._lock:
            self.track_index = index
            track = self.content.tracks[index]
            if self.clip.value != self.labels[index]:
                self.clip.value = self.labels[index]  # type: ignore[misc]  # viser's stub
            self.slider.max = track.frames - 1
            self._plots(track)
            self.show(index, 0)

    def _plots(self, track: Track) -> None:
        gui = self.server.gui
        time_s = np.arange(track.frames) / track.fps
        for plot in (self.error_plot, self.contact_plot):
            if plot is not None:
                plot.remove()
        self.error_plot = None
        if track.error_mm is not None:
            self.error_plot = gui.add_uplot((time_s, track.error_mm),
                                            _series_named(["tracking error (mm)"]),
                                            title="mean body-position error (mm) vs s",
                                            aspect=2.0, scales=PLAIN_X)
        rows = [time_s, track.ref_contacts[:, 0] + 2.0, track.ref_contacts[:, 1] + 4.0]
        names = ["reference left", "reference right"]
        if track.contacts is not None:
            rows += [track.contacts[:, 0] + 2.05, track.contacts[:, 1] + 4.05]
            names += ["measured left", "measured right"]
        self.contact_plot = gui.add_uplot(tuple(np.asarray(r, float) for r in rows),
                                          _series_named(names),
                                          title="foot contacts (high: down) vs s",
                                          aspect=2.0, scales=PLAIN_X)

    def show(self, index: int, frame: int) -> None:
        """Pose the robot (rollout, else reference) and the ghost at ``frame``."""
        with self._lock:
            track = self.content.tracks[index]
            frame = int(np.clip(frame, 0, track.frames - 1))
            self.frame = frame
            if int(self.slider.value) != frame:
                self.slider.value = frame  # type: ignore[misc]  # settable; viser's stub
            ref = track.ref_qpos[frame]
            robot = track.qpos[frame] if track.qpos is not None else None
            if self.ghost and not self.show_ghost.value:
                ref = ref.copy()
                ref[2] -= 100.0  # the ghost out of sight, below the floor
            self.mj.update_from_mjdata(self.scene.pose(robot, ref))
            self._overlays(track, frame)
            self.status.content = _status(track, frame)

    def _overlays(self, track: Track, frame: int) -> None:
        scene = self.server.scene
        visible = bool(self.show_support.value)
        com = np.array([[*track.com_ground[frame], 0.002]])
        scene.add_point_cloud("/fixed_bodies/com_ground", com, COM_RGB, point_size=0.04,
                              point_shape="circle", visible=visible)
        outline = support_outline(track.support_corners[frame], track.ref_contacts[frame])
        segments = np.concatenate([outline, np.full((*outline.shape[:2], 1), 0.002)], axis=-1)
        if len(segments) == 0:
            segments = np.zeros((1, 2, 3))
        scene.add_line_segments("/fixed_bodies/support", segments, SUPPORT_RGB,
                                thickness=0.006, visible=visible and len(outline) > 0)

    def toggle_play(self) -> None:
        self.playing = not self.playing
        self.play_button.label = "pause" if self.playing else "play"

    def _play_loop(self) -> None:
        last, position = time.monotonic(), 0.0
        while not self._stop.wait(1.0 / FRAME_RATE_HZ):
            now = time.monotonic()
            if self.playing and self.content.tracks:
                track = self.content.tracks[self.track_index]
                position = (self.frame if int(position) != self.frame else position)
                position += (now - last) * track.fps * float(self.speed.value)
                self.show(self.track_index, int(position) % track.frames)
                position %= track.frames
            last = now

    # -- a run folder ----------------------------------------------------------------------
    def refresh_run(self) -> None:
        """Read the run's curves and sampling probabilities again (it may be training)."""
        run = self.content.run
        assert run is not None
        rows = read_rows(run / "metrics.jsonl")
        for key, plot in self.curve_plots.items():
            iterations, values = series(rows, key)
            if len(iterations):
                plot.data = (iterations, values)
        history = sampling_series(run)
        if history is None:
            return
        names, iterations, probs = history
        if self.sampling_plot is not None:
            self.sampling_plot.remove()
        with self.training:
            self.sampling_plot = self.server.gui.add_uplot(
                (iterations, *probs.T), _series_named(names),
                title="sampling probability per clip vs iteration", aspect=1.5, scales=PLAIN_X)

    def _refresh_loop(self) -> None:
        while not self._stop.wait(RUN_REFRESH_S):
            self.refresh_run()

    def scene_nodes(self) -> list[str]:
        """Names of the page's scene nodes (``/bodies/<body>/...`` for the meshes), from
        viser's node registry: what a connected browser is sent."""
        return sorted(self.server.scene._handle_from_node_name)  # no public listing in viser

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.server.stop()


COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")


PLAIN_X = {"x": uplot.Scale(time=False, auto=True)}  # uPlot reads x as dates otherwise


def _series_named(names: list[str]) -> tuple[uplot.Series, ...]:
    """The x series, then one coloured line per name."""
    return (uplot.Series(label="x"),) + tuple(
        uplot.Series(label=n, stroke=COLOURS[i % len(COLOURS)], width=2)
        for i, n in enumerate(names))


def _status(track: Track, frame: int) -> str:
    lr = ("left", "right")
    ref = "/".join(s for s, d in zip(lr, track.ref_contacts[frame], strict=True) if d) or "none"
    line = f"frame {frame} of {track.frames - 1} · {frame / track.fps:.2f} s · reference " \
           f"feet down: {ref}"
    if track.contacts is not None and track.error_mm is not None:
        got = "/".join(s for s, d in zip(lr, track.contacts[frame], strict=True) if d) or "none"
        line += f" · measured: {got} · error {track.error_mm[frame]:.0f} mm"
    return line
