"""RGB teleoperation on real pictures and a real street recording from registry packages:
scikit-image's astronaut photo and OpenCV's `vtest.avi` (Debian's opencv-doc)."""

import json

import numpy as np
import pytest

from ams.assets import sample_video
from ams.teleop.filter import OneEuroFilter

from .conftest import run_ams


def test_the_one_euro_filter_smooths_a_still_pose_and_follows_a_move():
    rng = np.random.default_rng(0)
    f = OneEuroFilter(min_cutoff_hz=1.5, beta=2.0)
    t = np.arange(0, 4, 1 / 30)
    still = 0.3 + 0.01 * rng.standard_normal((len(t), 33, 3))
    out = np.stack([f(x, s) for x, s in zip(still, t, strict=True)])
    assert out[30:].std() < 0.4 * still[30:].std()  # jitter of a still pose
    f.reset()
    step = np.where(t[:, None, None] < 1.0, 0.0, 1.0) * np.ones((len(t), 33, 3))
    out = np.stack([f(x, s) for x, s in zip(step, t, strict=True)])
    assert np.all(np.abs(out[t > 1.5] - 1.0) < 0.05)  # a move is followed within 0.5 s


def test_the_astronaut_is_found_in_metres_with_her_legs_out_of_the_frame():
    from skimage import data

    from ams.teleop.estimator import PoseEstimator

    with PoseEstimator(video=False) as estimator:
        person = estimator.estimate(data.astronaut())
    assert person is not None
    hips = person.world[[23, 24]]
    assert np.linalg.norm(hips.mean(axis=0)) < 0.02  # world landmarks are hip-centred
    assert 0.3 < -person.world[0, 1] < 0.9  # the nose above the hips (y points down)
    assert 0.2 < np.linalg.norm(person.world[11] - person.world[12]) < 0.6  # shoulders
    assert not person.legs_visible  # a portrait: the legs are out of the frame


@pytest.mark.slow
def test_teleop_on_a_street_recording(stream_runs, tmp_path):
    runs = stream_runs.parent
    out = tmp_path / "teleop"
    result = run_ams("teleop", "--policy", runs / "stream_zero.onnx", "--video",
                     sample_video(), "--max-frames", "260", "--width", "640", "--height",
                     "480", "--out", out, "--json", "--no-side-by-side")
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    statuses = summary["statuses"]
    # The first ~16 s show only distant pedestrians; later one walks close to the camera.
    assert statuses["no person: holding the standing pose"] > 100 and statuses["tracking"] > 5
    assert summary["policy_steps"] == pytest.approx(260 * 5, abs=6)  # 10 fps → 50 Hz
    assert run_ams("motion", "check", out / "reference.npz").returncode == 0
    with np.load(out / "landmarks.npz") as marks, np.load(out / "rollout.npz") as rollout:
        status = marks["status"]
        seen = np.flatnonzero(status != "no person: holding the standing pose")
        assert np.isnan(marks["world"][: seen[0]]).all() and not np.isnan(
            marks["world"][seen]).any()
        ref = rollout["ref_qpos"]
        # Ticks run after each frame up to its time: those before the first person's frame
        # are the ticks up to the frame before it.
        first = int(round(marks["t"][seen[0] - 1] / float(rollout["dt"])))
        standing = ref[0]
        assert np.allclose(ref[:first, 7:], standing[7:])  # nobody: the standing pose
        assert not np.allclose(ref[first + 25:, 7:], standing[7:])  # then the person's
        # Several pedestrians are in view: the followed one does not jump between them.
        centres = marks["image"][seen][:, [23, 24]].mean(axis=1)
        steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
        consecutive = np.diff(seen) == 1
        assert np.all(steps[consecutive] < 0.15)
    latency = json.loads((out / "latency.json").read_text())
    assert len(latency["per_frame"]) == 260 and latency["frame_to_action_ms"]["p50"] > 0


@pytest.mark.slow
def test_the_side_by_side_video_shows_the_frame_beside_the_robot(stream_runs, tmp_path):
    runs = stream_runs.parent
    import av

    result = run_ams("teleop", "--policy", runs / "stream_zero.onnx", "--video",
                     sample_video(), "--max-frames", "20", "--out", tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    with av.open(str(tmp_path / "side_by_side.mp4")) as video:
        frames = [f.to_ndarray(format="rgb24") for f in video.decode(video=0)]
    assert len(frames) == 20
    height, width, _ = frames[0].shape
    source = next(iter(av.open(str(sample_video())).decode(video=0))).to_ndarray(
        format="rgb24")
    assert width // 2 == 2 * round(source.shape[1] * height / source.shape[0] / 2)  # aspect kept
    robot_half = frames[-1][:, width // 2:].astype(float)
    assert robot_half.std() > 5  # a rendered scene, not a blank panel


def test_a_file_that_is_not_a_video_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(b"not a video at all")
    result = run_ams("teleop", "--policy", tmp_path / "none.onnx", "--video", bad)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "not a video" in lines[0]


def test_teleop_refuses_a_policy_that_reads_the_next_frames(runs, tmp_path):
    """The default student looks ahead in its clip."""
    result = run_ams("teleop", "--policy", runs / "student.onnx",
                     "--video", sample_video(), "--max-frames", "5", "--out",
                     tmp_path / "t", "--json", "--no-side-by-side")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "streamed reference" in lines[0]
