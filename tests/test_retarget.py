"""Retargeting on real human MoCap (CMU BVH from Debian, holosoma-retargeting demos) onto the
real G1 model: physical quality of the output, the feasibility filter, bad inputs, the CLI."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from ams.assets import ASSIMP_TESTMODELS, cmu_bvh, fetch_deb, joint_demos
from ams.errors import AmsError, ClipError
from ams.motion.clip import Clip
from ams.motion.library import Library
from ams.motion.validate import check_clip
from ams.retarget.bvh import parse_bvh
from ams.retarget.ik import FrameIK, FrameTargets, solve_clip
from ams.retarget.pipeline import Result, _sole_heights, resample_points, retarget_points
from ams.retarget.skeletons import KEYPOINTS, load_map
from ams.retarget.sources import read_bvh, read_joints
from ams.retarget.stream import MEDIAPIPE_33, MEDIAPIPE_TO_Z_UP, StreamRetargeter
from ams.retarget.targets import build_targets
from ams.robot import Robot
from ams.robot.dynamics import DynamicReport, dynamic_report

from .conftest import run_ams

CMU_FPS = 120
# CMU 01_01 (forward jumps): 6 s of walking and jumping after the T-pose frame.
WINDOW = slice(240, 960)

BOXING_MAP = {
    "pelvis": "Hips", "left_hip": "LeftHip", "left_knee": "LeftKnee", "left_ankle": "LeftAnkle",
    "left_toe": "LeftToes", "right_hip": "RightHip", "right_knee": "RightKnee",
    "right_ankle": "RightAnkle", "right_toe": "RightToes", "head": "Head",
    "left_shoulder": "LeftShoulder", "left_elbow": "LeftElbow", "left_wrist": "LeftWrist",
    "right_shoulder": "RightShoulder", "right_elbow": "RightElbow",
    "right_wrist": "RightWrist",
}


@pytest.fixture(scope="module")
def cmu_points() -> np.ndarray:
    return read_bvh(cmu_bvh("01_01")).keypoints()


@pytest.fixture(scope="module")
def cmu_result(g1_23: Robot, cmu_points: np.ndarray) -> Result:
    return retarget_points("cmu_01_01", "01_01.bvh", cmu_points[WINDOW], CMU_FPS, g1_23)


def _bvh_text(frames: int, declared: int | None = None) -> str:
    """A real CMU header with ``frames`` real motion lines from 01_01."""
    text = cmu_bvh("01_01").read_text()
    head, _, motion = text.partition("MOTION")
    lines = [line for line in motion.splitlines() if line.strip()][2:]
    body = "\n".join(lines[WINDOW.start:WINDOW.start + frames])
    count = frames if declared is None else declared
    return f"{head}MOTION\nFrames: {count}\nFrame Time: 0.0083333\n{body}\n"


# --- physical quality on a real CMU clip -------------------------------------------------


def test_cmu_clip_mostly_kept_and_valid(cmu_result: Result) -> None:
    assert cmu_result.report.kept >= 0.9 * cmu_result.report.frames, cmu_result.report.reason()
    assert cmu_result.clips
    for clip in cmu_result.clips:
        assert check_clip(clip) == []
        assert clip.source == "mocap" and clip.fps == 50.0


def test_feet_in_contact_on_the_floor(cmu_result: Result) -> None:
    keep = cmu_result.report.kept_mask
    contacts = cmu_result.targets.contacts[keep]
    soles = cmu_result.measures.sole_z[keep]
    assert contacts.mean() > 0.3  # walking and landing: feet are down much of the time
    assert np.abs(soles[contacts]).max() <= 0.01
    # A jump: both feet leave the floor at some point, so the floor is not imposed blindly.
    assert (soles.min(axis=1) > 0.05).any()


def test_no_ground_penetration(cmu_result: Result) -> None:
    keep = cmu_result.report.kept_mask
    assert cmu_result.measures.lowest_foot[keep].min() >= -0.01
    assert cmu_result.measures.lowest_body[keep].min() >= 0.0


def test_foot_flat_while_in_contact(cmu_result: Result, g1_23: Robot) -> None:
    ankle = g1_23.body_index(g1_23.foot_bodies[0])
    for clip in cmu_result.clips:
        w, x, y, z = np.moveaxis(clip.body_quat_w[:, ankle], -1, 0)
        up_z = 1.0 - 2.0 * (x * x + y * y)  # z component of the foot's z axis
        assert np.all(up_z[clip.contacts[:, 0]] > np.cos(np.radians(5.0)))


def test_joint_limits_and_speeds_held(cmu_result: Result, g1_23: Robot) -> None:
    """Inside the soft ranges (where the tracking task's joint-limit penalty is zero)."""
    low, high = g1_23.soft_joint_limits.T
    for clip in cmu_result.clips:
        assert np.all(clip.joint_pos >= low - 1e-3) and np.all(clip.joint_pos <= high + 1e-3)
        assert np.all(np.abs(clip.joint_vel) <= g1_23.velocity_limit + 1e-3)


def _dynamics(robot: Robot, clip: Clip) -> DynamicReport:
    """What `ams motion check --dynamic` reads of a clip, under its own contact labels."""
    return dynamic_report(robot, clip.root_pos, clip.root_quat, clip.joint_pos,
                          clip.contacts, clip.fps)


def test_jumps_are_free_falls_with_the_flight_filter(cmu_result: Result, g1_23: Robot,
                                                      cmu_points: np.ndarray) -> None:
    """01_01's forward jumps, scaled to the G1 in space but not in time, fall at ~0.75 g
    with the push-off smeared into the air: by default (no flight filter) frames need
    ground force with no foot down (`ams motion check --dynamic`'s column); with
    ``ballistic=True`` none does, and the pieces still pass every clip check."""
    def unsupported_s(clip: Clip) -> float:
        return _dynamics(g1_23, clip).longest_unsupported_s

    assert "flight_filter" not in cmu_result.summary()
    assert max(unsupported_s(c) for c in cmu_result.clips) >= 0.3  # a 0.4 s jump or more
    flown = retarget_points("cmu_01_01", "01_01.bvh", cmu_points[WINDOW], CMU_FPS, g1_23,
                            ballistic=True)
    reports = {c.name: r for c, r in zip(flown.clips, flown.flights, strict=True)}
    assert sum(r.unsupported_before for r in reports.values()) >= 15
    for clip in flown.clips:
        assert reports[clip.name].unsupported_after == 0 and unsupported_s(clip) == 0.0
        assert flown.summary()["flight_filter"][clip.name]["unsupported_after"] == 0
        assert check_clip(clip) == []


def test_froude_time_makes_the_jumps_fall_closer_to_g(cmu_result: Result, g1_23: Robot,
                                                     cmu_points: np.ndarray) -> None:
    """Scaled in space by s (the G1's legs over the human's), a motion keeps gravity only if
    its time is scaled by √s too: the clip gets shorter by that factor, and its jumps need
    less ground force where no foot is down than the motion scaled in space alone."""
    def unsupported_count(result: Result) -> int:
        return sum(int(_dynamics(g1_23, c).unsupported.sum()) for c in result.clips)

    timed = retarget_points("cmu_01_01", "01_01.bvh", cmu_points[WINDOW], CMU_FPS, g1_23,
                            froude=True)
    assert 0.8 < timed.time_scale < 0.95  # √(G1 leg / human leg)
    assert timed.summary()["time_scale"] == round(timed.time_scale, 4)
    assert "time_scale" not in cmu_result.summary()
    ratio = timed.report.frames / cmu_result.report.frames
    assert ratio == pytest.approx(timed.time_scale, abs=0.01)
    assert unsupported_count(timed) < 0.7 * unsupported_count(cmu_result)
    assert all(check_clip(c) == [] for c in timed.clips)


def test_hands_and_feet_track_the_scaled_human(cmu_result: Result) -> None:
    errors = cmu_result.measures.ee_error[cmu_result.report.kept_mask]
    assert errors.mean() < 0.02
    assert errors.max() < 0.05


def test_29dof_variant_retargets_too(g1_29: Robot, cmu_points: np.ndarray) -> None:
    result = retarget_points("cmu_29", "01_01.bvh", cmu_points[240:600], CMU_FPS, g1_29)
    # The window opens mid-jump: only the frames before the first landing are cut.
    assert set(result.report.fired) <= {"unsupported_start"}, result.report.reason()
    assert result.report.segments == [(result.report.segments[0][0], result.report.frames)]
    assert result.report.segments[0][0] <= 20  # 0.4 s of the window's opening flight
    assert all(check_clip(c) == [] for c in result.clips)
    assert result.measures.ee_error.mean() < 0.02


def test_lifted_clip_is_put_back_on_the_floor(g1_23: Robot, cmu_points: np.ndarray) -> None:
    lifted = cmu_points[240:600].copy()
    lifted[..., 2] += 1.0  # the same motion one metre up: the floor comes from the data
    result = retarget_points("lifted", "lifted", lifted, CMU_FPS, g1_23)
    keep = result.report.kept_mask
    assert keep.mean() > 0.5
    contacts = result.targets.contacts[keep]
    assert np.abs(result.measures.sole_z[keep][contacts]).max() <= 0.01


# --- the feasibility filter -------------------------------------------------------------


def test_filter_rejects_an_upside_down_clip(g1_23: Robot, cmu_points: np.ndarray) -> None:
    flipped = cmu_points[240:600] * np.array([1.0, -1.0, -1.0])  # 180° about x
    result = retarget_points("flipped", "flipped", flipped, CMU_FPS, g1_23)
    assert result.report.status == "rejected" and not result.clips
    assert {"not_upright", "root_too_low"} <= set(result.report.fired)
    assert result.report.fired["not_upright"][0] == (0, result.report.frames)
    assert "not_upright" in result.report.reason()


def test_filter_rejects_hanging_from_bars(g1_23: Robot) -> None:
    human = read_bvh(cmu_bvh("01_03"))  # CMU subject 1 climbing and hanging in a playground
    result = retarget_points("hang", human.origin, human.keypoints()[480:1200], human.fps,
                             g1_23)
    assert result.report.status == "rejected"
    start, stop = result.report.fired["airborne_too_long"][0]
    assert stop - start > 0.8 * result.report.frames


def test_leaning_on_something_is_cut_by_the_balance_rule(g1_23: Robot) -> None:
    """Feet flat on the floor, the CoM far beyond the toes for two seconds: only a hand
    on a wall could hold that, so the balance rule cuts it and says where."""
    from ams.retarget.feasibility import Measures, evaluate
    from ams.robot.dynamics import dynamic_report

    from .test_support import _leaning

    lean = _leaning(g1_23, 0.35, frames=100)
    report = dynamic_report(g1_23, lean.root_pos, lean.root_quat, lean.joint_pos,
                            lean.contacts, lean.fps)
    frames = lean.frames
    m = Measures(sole_z=np.zeros((frames, 2)), lowest_foot=np.zeros(frames),
                 lowest_body=np.full(frames, 0.3), tilt_deg=np.full(frames, 20.0),
                 pelvis_z=lean.root_pos[:, 2].copy(), self_depth=np.zeros(frames),
                 ee_error=np.zeros((frames, 4)), cop_excursion=report.excursion_m,
                 root_vel=np.zeros((frames, 3)))
    result = evaluate(g1_23, lean.joint_pos, lean.joint_vel, lean.contacts, m, lean.fps)
    assert result.status == "rejected"
    assert result.fired["unsupported_balance"] == [(0, frames)]


def test_standing_on_a_step_above_the_floor_is_cut_by_the_balance_rule(g1_23: Robot) -> None:
    """Upright and still with both soles 4 cm up for 1.2 s (below the airborne rule's
    5 cm, above contact): nothing but a step carries that weight, so the balance rule
    cuts those frames and keeps the standing around them."""
    from ams.retarget.feasibility import Measures, evaluate
    from ams.robot.dynamics import dynamic_report

    from .test_support import _leaning

    clip = _leaning(g1_23, 0.0, frames=200)
    contacts = clip.contacts.copy()
    contacts[70:130] = False
    report = dynamic_report(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos, contacts,
                            clip.fps)
    frames = clip.frames
    sole_z = np.zeros((frames, 2))
    sole_z[70:130] = 0.04
    m = Measures(sole_z=sole_z, lowest_foot=sole_z.min(1), lowest_body=np.full(frames, 0.3),
                 tilt_deg=np.zeros(frames), pelvis_z=clip.root_pos[:, 2].copy(),
                 self_depth=np.zeros(frames), ee_error=np.zeros((frames, 4)),
                 cop_excursion=report.excursion_m, root_vel=np.zeros((frames, 3)))
    result = evaluate(g1_23, clip.joint_pos, clip.joint_vel, contacts, m, clip.fps)
    assert result.fired["unsupported_balance"] == [(70, 130)]
    assert set(result.fired) == {"unsupported_balance"}
    assert result.segments == [(0, 68), (132, 200)]


def test_kept_clips_start_standing_on_a_foot(cmu_result: Result) -> None:
    m = cmu_result.measures
    assert m.cop_excursion is not None and m.root_vel is not None
    for start, _ in cmu_result.report.segments:
        assert cmu_result.targets.contacts[start].any()
        assert m.sole_z[start].min() <= 0.01
        assert m.root_vel[start, 2] >= -0.3
    # Jumps land: short CoP spikes at touch-down do not cut the clip.
    assert cmu_result.report.kept >= 0.9 * cmu_result.report.frames


def test_a_clip_starting_mid_fall_starts_later(g1_23: Robot, cmu_points: np.ndarray) -> None:
    """Leading frames of flight (both feet up, sinking) are trimmed, not taken as a start."""
    result = retarget_points("cmu", "01_01.bvh", cmu_points[WINDOW], CMU_FPS, g1_23)
    airborne = np.flatnonzero(result.measures.sole_z.min(axis=1) > 0.05)
    assert len(airborne), "01_01 has jumps"
    take_off = int(airborne[0])
    late = retarget_points("late", "01_01.bvh",
                           cmu_points[WINDOW][int(take_off * CMU_FPS / 50) + 6:], CMU_FPS,
                           g1_23)
    first = late.report.segments[0][0]
    assert late.targets.contacts[first].any() and late.measures.sole_z[first].min() <= 0.01


# --- joint-position arrays --------------------------------------------------------------


def test_omomo_joint_positions_retarget(g1_23: Robot) -> None:
    path = next(p for p in joint_demos() if p.name == "sub3_largebox_003.pt")
    human = read_joints(path)
    assert human.fps == 30.0 and human.positions.shape[1:] == (52, 3)
    result = retarget_points(human.name, human.origin, human.keypoints()[80:200], human.fps,
                             g1_23)
    assert result.clips and all(check_clip(c) == [] for c in result.clips)
    assert result.measures.ee_error[result.report.kept_mask].mean() < 0.03


def test_holosoma_mocap_npy_layout_is_detected() -> None:
    path = next(p for p in joint_demos() if p.suffix == ".npy")
    human = read_joints(path)
    assert human.fps == 120.0 and len(human.joint_names) == 53
    points = human.keypoints()
    assert points[:, 0, 2].mean() > 0.5  # Z-up, pelvis above the floor


def test_joint_array_without_names_says_what_to_add(tmp_path: Path) -> None:
    path = tmp_path / "walk.npy"
    np.save(path, np.zeros((10, 7, 3)))
    with pytest.raises(ClipError, match=r"walk\.npy: 7 joints.*walk\.npy\.json"):
        read_joints(path)


# --- incremental, warm-started IK (for a landmark stream) -------------------------------


def test_frame_by_frame_equals_batch(g1_23: Robot, cmu_points: np.ndarray) -> None:
    points = resample_points(cmu_points[240:360], CMU_FPS, 50.0)
    batch_ik = FrameIK(g1_23)
    targets = build_targets(points, batch_ik.skeleton, 50.0)
    batch = solve_clip(batch_ik, targets, 50.0)
    stream = FrameIK(g1_23)
    online = np.stack([stream.solve(FrameTargets.at(targets, t), 0.02)
                       for t in range(targets.frames)])
    np.testing.assert_allclose(online, batch, atol=1e-9)


def _as_mediapipe(points: np.ndarray) -> np.ndarray:
    """Keypoints (T, K, 3) as MediaPipe world landmarks (T, 33, 3): hip-centred, y down."""
    landmarks = np.zeros((len(points), 33, 3))
    for key, indices in MEDIAPIPE_33.items():
        if key not in ("pelvis", "chest"):  # both are midpoints of mapped landmarks
            landmarks[:, list(indices)] = points[:, [KEYPOINTS.index(key)]]
    landmarks -= landmarks[:, [23, 24]].mean(axis=1, keepdims=True)
    return landmarks @ MEDIAPIPE_TO_Z_UP


def test_mediapipe_stream_follows_the_offline_retarget(g1_23: Robot,
                                                       cmu_points: np.ndarray) -> None:
    points = resample_points(cmu_points[240:720], CMU_FPS, 30.0)  # 4 s, 120 frames
    stream = StreamRetargeter(g1_23, fps=30.0)
    online = np.stack([stream.step(frame) for frame in _as_mediapipe(points)])
    offline = retarget_points("offline", "offline", points, 30.0, g1_23, fps=30.0)
    settled = slice(stream.calibration_frames, None)
    joints = g1_23.qpos_adr
    diff = np.abs(online[settled, joints] - offline.qpos[settled, joints])
    assert np.median(diff) < 0.05 and diff.mean() < 0.1
    low, high = g1_23.joint_limits.T
    assert np.all(online[:, joints] >= low - 1e-3) and np.all(online[:, joints] <= high + 1e-3)
    # Hip-centred input, yet the lowest foot stands on the floor while the clip's feet do.
    soles = _sole_heights(stream.ik, online)
    standing = offline.targets.contacts.any(axis=1)
    assert np.abs(soles.min(axis=1)[standing]).max() < 0.02


# --- BVH robustness ---------------------------------------------------------------------


def test_frame_count_mismatch_is_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "short.bvh"
    path.write_text(_bvh_text(40, declared=50))
    with pytest.warns(UserWarning, match="declares 50 frames, file has 40"):
        bvh = parse_bvh(path)
    assert bvh.frames == 40 and len(bvh.joint_names) == 31


def test_real_file_with_wrong_frame_count_and_a_custom_map(tmp_path: Path) -> None:
    map_path = tmp_path / "boxing.json"
    map_path.write_text(json.dumps({"name": "boxing", "joints": BOXING_MAP}))
    with pytest.warns(UserWarning, match="declares 3069 frames, file has 3070"):
        human = read_bvh(ASSIMP_TESTMODELS.root / "Boxing_Toes.bvh",
                         skeleton=load_map(map_path))
    points = human.keypoints(load_map(map_path))
    leg = np.linalg.norm(points[:, 1] - points[:, 2], axis=-1).mean()
    assert 0.3 < leg < 0.6  # centimetres detected: a human thigh in metres


@pytest.mark.parametrize(("case", "message"), [
    ("nan", "NaN or infinite values"),
    ("no_motion", "no MOTION section"),
    ("zero_frames", "zero frames"),
    ("unknown_channel", "unknown channel 'Wrotation'"),
    ("short_row", "frame 3 has"),
])
def test_broken_bvh_is_one_clear_error(tmp_path: Path, case: str, message: str) -> None:
    text = _bvh_text(10)
    head, _, motion = text.partition("MOTION")
    lines = motion.splitlines()
    if case == "nan":
        lines[5] = lines[5].replace(lines[5].split()[7], "nan", 1)
        text = head + "MOTION" + "\n".join(lines)
    elif case == "no_motion":
        text = head
    elif case == "zero_frames":
        text = head + "MOTION\nFrames: 0\nFrame Time: 0.0083333\n"
    elif case == "unknown_channel":
        text = text.replace("Xrotation", "Wrotation", 2)
    elif case == "short_row":
        lines[6] = " ".join(lines[6].split()[:-1])
        text = head + "MOTION" + "\n".join(lines)
    path = tmp_path / f"{case}.bvh"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ClipError) as caught:
            parse_bvh(path)
    assert str(path) in str(caught.value) and message in str(caught.value)
    assert "\n" not in str(caught.value)


# --- the command line -------------------------------------------------------------------


@pytest.mark.slow
def test_cli_retargets_into_a_library_and_resumes(tmp_path: Path) -> None:
    source = tmp_path / "walk_jump.bvh"
    source.write_text(_bvh_text(480))  # 4 s at 120 fps
    out = tmp_path / "lib"
    first = run_ams("retarget", source, "--out", out)
    assert first.returncode == 0, first.stderr
    assert "walk_jump" in first.stdout
    library = Library.open(out)
    assert library.entries and all(e.source == "mocap" for e in library.entries.values())
    report = json.loads((out / "retarget_report.json").read_text())["clips"]
    assert report[0]["frames_kept"] > 0
    png = out / report[0]["preview"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert run_ams("motion", "check", out).returncode == 0
    manifest = (out / "manifest.json").read_bytes()
    again = run_ams("retarget", source, "--out", out)
    assert again.returncode == 0, again.stderr
    assert (out / "manifest.json").read_bytes() == manifest
    assert json.loads((out / "retarget_report.json").read_text())["clips"] == report


def test_cli_bad_bvh_is_one_error_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.bvh"
    path.write_text(_bvh_text(10).replace("MOTION", "MOTON"))
    result = run_ams("retarget", path, "--out", tmp_path / "lib")
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert errors == [f"error: {path}: no MOTION section"]


def test_cli_amass_without_body_model_names_what_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "amass_clip.npz"
    np.savez(path, poses=np.zeros((4, 156)))
    result = run_ams("retarget", path, "--format", "amass", "--out", tmp_path / "lib")
    assert result.returncode == 2
    line = result.stderr.strip().splitlines()[-1]
    assert "--body-model DIR" in line and "SMPLH_NEUTRAL.npz" in line


def test_amass_body_model_folder_is_checked(tmp_path: Path) -> None:
    from ams.retarget.sources import require_body_model

    with pytest.raises(AmsError, match="none of SMPLH_NEUTRAL.npz"):
        require_body_model(tmp_path)


@pytest.mark.slow
def test_bench_prints_one_json_object() -> None:
    result = run_ams("bench", "retarget", "--json", "--frames", "60")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["frames"] == 60 and data["frames_per_s"] > 0
    assert data["ee_error_mean_m"] < 0.05
    assert data["baseline"].startswith("cold-start") and data["speedup_vs_baseline"] > 0


def test_debian_asset_is_checked_against_its_pin(tmp_path: Path) -> None:
    fake = tmp_path / ASSIMP_TESTMODELS.deb_name
    fake.write_bytes(b"not the package")
    with pytest.raises(AmsError, match="does not match the pinned"):
        fetch_deb(ASSIMP_TESTMODELS, deb=fake, force=True)
    assert ASSIMP_TESTMODELS.stamp.exists()  # the cached copy is left alone


SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
# A standing adult (1.7 m), arms down: native SMPL joint order, metres, Z-up, x forward.
REST_JOINTS = np.array([
    [0, 0, .95], [0, .09, .88], [0, -.09, .88], [0, 0, 1.05], [.01, .09, .50], [.01, -.09, .50],
    [0, 0, 1.18], [-.02, .09, .08], [-.02, -.09, .08], [0, 0, 1.30], [.12, .09, .02],
    [.12, -.09, .02], [0, 0, 1.50], [0, .08, 1.45], [0, -.08, 1.45], [.03, 0, 1.62],
    [0, .18, 1.42], [0, -.18, 1.42], [0, .21, 1.15], [0, -.21, 1.15], [.05, .22, .90],
    [.05, -.22, .90]])


def _body_model(folder: Path) -> np.ndarray:
    """A skeleton-only SMPL-H body model (the licensed one is never shipped): its mesh is
    the joints themselves, so J_regressor is the identity."""
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "SMPLH_NEUTRAL.npz", v_template=REST_JOINTS,
             shapedirs=np.zeros((22, 3, 16)), J_regressor=np.eye(22),
             kintree_table=np.stack([SMPL_PARENTS, np.arange(22)]))
    return REST_JOINTS


def test_amass_forward_kinematics_of_the_body_model(tmp_path: Path) -> None:
    from scipy.spatial.transform import Rotation

    from ams.retarget.smpl import SMPL_BODY_JOINTS, amass_joint_positions

    rest = _body_model(tmp_path / "model")
    poses = np.zeros((3, 156))
    knee = SMPL_BODY_JOINTS.index("left_knee")
    poses[2, 3 * knee] = np.pi / 2  # bend the left knee 90° about x on the last frame
    trans = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 0.0]])
    np.savez(tmp_path / "clip.npz", poses=poses, trans=trans, betas=np.zeros(16),
             mocap_framerate=120.0)
    positions, fps = amass_joint_positions(tmp_path / "clip.npz",
                                           tmp_path / "model" / "SMPLH_NEUTRAL.npz")
    assert fps == 120.0 and positions.shape == (3, 22, 3)
    np.testing.assert_allclose(positions[1], rest + [1.0, 2.0, 0.0], atol=1e-12)
    ankle = SMPL_BODY_JOINTS.index("left_ankle")
    bend = Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()
    np.testing.assert_allclose(positions[2, ankle], positions[2, knee] + bend @ (
        rest[ankle] - rest[knee]), atol=1e-12)
    untouched = [j for j in range(22) if SMPL_BODY_JOINTS[j] not in ("left_ankle",
                                                                      "left_foot")]
    np.testing.assert_allclose(positions[2, untouched], positions[1, untouched], atol=1e-12)


@pytest.mark.slow
def test_cli_retargets_an_amass_clip_with_the_users_body_model(tmp_path: Path) -> None:
    from ams.motion.library import Library
    from ams.motion.validate import check_clip

    _body_model(tmp_path / "model")
    frames = 120
    poses = np.zeros((frames, 156))
    t = np.arange(frames) / 60.0
    poses[:, 3 * 16 + 2] = -0.6 * np.sin(np.pi * t)  # left shoulder raises and lowers
    trans = np.stack([0.2 * t, 0 * t, 0 * t], axis=1)  # drifting forward
    np.savez(tmp_path / "wave.npz", poses=poses, trans=trans, betas=np.zeros(16),
             mocap_framerate=60.0)
    result = run_ams("retarget", tmp_path / "wave.npz", "--format", "amass", "--body-model",
                     tmp_path / "model", "--out", tmp_path / "lib")
    assert result.returncode == 0, result.stderr
    library = Library.open(tmp_path / "lib")
    [name] = library.entries
    clip = library.load(name)
    assert check_clip(clip) == [] and clip.source == "mocap"
    assert abs(clip.frames - 100) <= 1  # 2 s at 50 fps
    assert clip.root_pos[-1, 0] - clip.root_pos[0, 0] > 0.2  # it travelled forward


def test_retargeted_motion_is_smooth_enough_to_follow(g1_23: Robot, cmu_points: np.ndarray):
    """The IK follows every wobble of the MoCap keypoints and of its own warm start: without
    the low-pass filter, CMU 01_01's pelvis accelerates at a median 4.7 m/s² (p99 87) and
    its joints at p99 ≈ 330 rad/s², while the person stands and steps. A robot cannot
    follow that, and its finite-difference velocities (observed and rewarded) are noise."""
    from ams.retarget import pipeline

    def roughness(cutoff: float | None) -> tuple[float, float]:
        result = retarget_points("cmu_01_01", "01_01.bvh", cmu_points, CMU_FPS, g1_23,
                                 smoothing_hz=cutoff)
        q = result.qpos[10:]  # after the IK's cold start
        root = np.linalg.norm(np.diff(q[:, :3], 2, axis=0), axis=1) * 50.0 ** 2
        joints = np.abs(np.diff(q[:, g1_23.qpos_adr], 2, axis=0)) * 50.0 ** 2
        return float(np.percentile(root, 99)), float(np.percentile(joints, 99))

    raw_root, raw_joints = roughness(None)
    root, joints = roughness(pipeline.SMOOTHING_HZ)
    assert root < 25.0 and joints < 150.0, (root, joints)
    assert root < raw_root / 2 and joints < raw_joints / 2, (raw_root, raw_joints)
