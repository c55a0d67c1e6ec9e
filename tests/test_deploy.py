"""ONNX export and sim2sim from the exported file alone."""

import json
import subprocess
import sys

import numpy as np
import onnx
import pytest
import torch

from ams.deploy.play import Player
from ams.deploy.policy_file import load_policy_file
from ams.evaluate.policy import Policy
from ams.evaluate.rollout import evaluation_task
from ams.learn.config import config_from_run
from ams.learn.rundir import RunDir
from ams.motion.library import Library
from ams.task.env import TrackingEnv

from .conftest import lopsided_clip, run_ams, swapped_joint_policy

pytestmark = pytest.mark.slow  # real PPO and DAgger runs and CLI subprocesses


def test_export_is_one_file_with_the_metadata_deployments_read(runs, g1_23):
    files = sorted(p.name for p in runs.iterdir() if p.name.startswith("student.onnx"))
    assert files == ["student.onnx"]  # weights inside, no side .onnx.data file
    meta = {p.key: p.value for p in onnx.load(str(runs / "student.onnx")).metadata_props}
    assert meta["joint_names"].split(",") == g1_23.joint_names
    np.testing.assert_allclose([float(v) for v in meta["joint_stiffness"].split(",")],
                               g1_23.kp, rtol=1e-5)
    for key in ("joint_damping", "default_joint_pos", "action_scale", "observation_names",
                "observation_history_lengths", "anchor_body_name", "body_names"):
        assert meta[key]
    layout = json.loads(meta["ams_observation_layout"])
    # 5 × 75 + 35, and the look-ahead's 6 × (23 + 9)
    assert sum(t["size"] * t["history"] for t in layout) == 410 + 6 * 32


def assert_play_observes_as_training(run, onnx_path, g1_23, clip=None, steps: int = 30
                                     ) -> None:
    """`ams play`'s observation and the ONNX actions equal the training code's, step by
    step along a clip (default: the library's balance clip)."""
    cfg = config_from_run(RunDir(run).read_config(), run)
    clip = clip or Library.open(run.parent / "lib").load("balance")
    env = TrackingEnv(evaluation_task(cfg.task, False), g1_23, [clip], 1)
    ids = torch.arange(1)
    obs = env.reset_to(ids, ids, torch.zeros_like(ids))
    policy = Policy(run, obs, env.num_actions)
    exported = load_policy_file(onnx_path)
    player = Player(exported, g1_23)
    mine = player.reset(clip)
    for _ in range(steps):
        np.testing.assert_allclose(mine, obs["student"].numpy(), atol=1e-4)
        np.testing.assert_allclose(exported(mine), policy(obs).numpy(), atol=1e-4)
        obs, _, _, _ = env.step(policy(obs))
        mine = player.step(mine)


def test_onnx_actions_and_observations_equal_the_training_code(runs, g1_23):
    assert_play_observes_as_training(runs / "student", runs / "student.onnx", g1_23)


def test_a_student_with_lookahead_and_base_state_plays_as_it_trained(lookahead_runs, g1_23):
    """On a clip that moves and turns; the look-ahead runs past its 40 frames' end
    (clamped, as in training)."""
    exported = load_policy_file(lookahead_runs.parent / "lookahead.onnx")
    names = [t["name"] for t in exported.layout]
    assert names[-5:] == ["ref_future_joint_pos", "ref_future_anchor_pos_ref",
                          "ref_future_anchor_ori_6d", "ref_anchor_pos_b", "base_lin_vel"]
    assert exported.layout[-3]["steps"] == [2, 5]
    assert sum(t["size"] * t["history"] for t in exported.layout) == 410 + 2 * 32 + 6
    assert_play_observes_as_training(lookahead_runs, lookahead_runs.parent / "lookahead.onnx",
                                     g1_23, lopsided_clip(g1_23), steps=39)


def test_play_reports_what_ams_eval_reports_without_importing_torch(runs):
    code = ("import json, sys; from pathlib import Path; from ams.deploy.run import "
            f"play_policy; r = play_policy(Path('{runs}/student.onnx'), Path('{runs}/lib')); "
            "print(json.dumps({'torch': 'torch' in sys.modules, 'groups': r['groups']}))")
    played = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                       text=True, check=True, timeout=300).stdout)
    assert played["torch"] is False
    result = run_ams("eval", "--policy", runs / "student", "--motions", runs / "lib", "--out",
                     runs / "ev")
    assert result.returncode == 0, result.stderr
    evaluated = json.loads((runs / "ev" / "metrics.json").read_text())["groups"]
    for group, values in evaluated.items():
        mine = played["groups"][group]
        assert mine["success_pct"] == values["success_pct"]
        assert mine["frames"] == values["frames"]
        assert abs(mine["g_mpjpe_mm"] - values["g_mpjpe_mm"]) < 1.0  # float32 vs float64


def test_play_refuses_a_policy_for_another_joint_order(runs, tmp_path):
    swapped_joint_policy(runs / "student.onnx", tmp_path / "swapped.onnx")
    result = run_ams("play", tmp_path / "swapped.onnx", "--motion", runs / "lib")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "joint order" in lines[0]


def test_exporting_a_teacher_run_needs_the_teacher_flag(runs, tmp_path):
    result = run_ams("export", runs / "teacher", "--out", tmp_path / "t.onnx")
    assert result.returncode == 2 and "--teacher" in result.stderr
    assert run_ams("export", runs / "teacher", "--teacher", "--out",
                   tmp_path / "t.onnx").returncode == 0
    assert load_policy_file(tmp_path / "t.onnx").kind == "teacher"


def test_an_embedded_reference_answers_each_time_step(runs, g1_23, tmp_path):
    """`ams export --motion CLIP`: BeyondMimic's layout, obs + time_step in, the actions
    and the clip's frame (clamped to its last) out."""
    import onnxruntime

    from ams.motion.clip import load_clip
    from ams.task.spec import tracked_bodies

    path = runs / "lib" / "balance.npz"
    result = run_ams("export", runs / "student", "--out", tmp_path / "ref.onnx",
                     "--motion", path)
    assert result.returncode == 0, result.stderr
    clip = load_clip(path)
    with_ref = onnxruntime.InferenceSession(str(tmp_path / "ref.onnx"))
    plain = onnxruntime.InferenceSession(str(runs / "student.onnx"))
    assert [i.name for i in with_ref.get_inputs()] == ["obs", "time_step"]
    size = load_policy_file(runs / "student.onnx").session.get_inputs()[0].shape[1]
    obs = np.random.default_rng(0).normal(size=(1, size)).astype(np.float32)
    bodies = [clip.body_names.index(b) for b in tracked_bodies(g1_23)]
    for step in (0, 7, clip.frames + 20):
        out = dict(zip([o.name for o in with_ref.get_outputs()], with_ref.run(
            None, {"obs": obs, "time_step": np.array([[step]], dtype=np.float32)}),
            strict=True))
        frame = min(step, clip.frames - 1)
        np.testing.assert_allclose(out["actions"], plain.run(None, {"obs": obs})[0],
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out["joint_pos"][0], clip.joint_pos[frame], atol=1e-6)
        np.testing.assert_allclose(out["body_quat_w"][0], clip.body_quat_w[frame, bodies],
                                   atol=1e-6)
        np.testing.assert_allclose(out["body_ang_vel_w"][0],
                                   clip.body_ang_vel_w[frame, bodies], atol=1e-5)
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "ref.onnx")).metadata_props}
    assert meta["ams_reference_clip"] == "balance"
    assert meta["ams_reference_frames"] == str(clip.frames)


def test_play_and_eval_agree_under_a_command_latency(runs):
    """`ams play --latency-ms 5` and `ams eval --latency-ms 5` hold the last targets for
    one physics step of each period: the same frames and errors, unlike no latency."""
    from ams.deploy.run import play_policy

    played = play_policy(runs / "student.onnx", runs / "lib", latency_ms=5.0)["groups"]
    prompt = play_policy(runs / "student.onnx", runs / "lib")["groups"]
    result = run_ams("eval", "--policy", runs / "student", "--motions", runs / "lib", "--out",
                     runs / "ev_late", "--latency-ms", "5")
    assert result.returncode == 0, result.stderr
    evaluated = json.loads((runs / "ev_late" / "metrics.json").read_text())["groups"]
    for group, values in evaluated.items():
        assert played[group]["frames"] == values["frames"]
        assert abs(played[group]["g_mpjpe_mm"] - values["g_mpjpe_mm"]) < 1.0
        assert played[group]["g_mpjpe_mm"] != prompt[group]["g_mpjpe_mm"]
    bad = run_ams("play", runs / "student.onnx", "--motion", runs / "lib", "--latency-ms", "3")
    assert bad.returncode == 2 and "multiple of the physics step" in bad.stderr


def test_play_with_stiff_limits_reports_each_clips_joint_overrun(runs):
    """`ams play --stiff-limits`: the same clips on the stiffest stable joint stops,
    recorded as such, each clip with how far a joint went past its range."""
    result = run_ams("play", runs / "student.onnx", "--motion", runs / "lib",
                     "--stiff-limits", "--json")
    assert result.returncode == 0, result.stderr
    stiff = json.loads(result.stdout)
    soft = json.loads(run_ams("play", runs / "student.onnx", "--motion", runs / "lib",
                              "--json").stdout)
    assert stiff["stiff_limits"] and not soft["stiff_limits"]
    assert [c["name"] for c in stiff["clips"]] == [c["name"] for c in soft["clips"]]
    assert all(c["joint_overrun_rad"] >= 0.0 for c in stiff["clips"] + soft["clips"])
