"""The paper's metrics on hand-built rollouts with known answers, and the table."""

import dataclasses
import json

import numpy as np
import pytest

from ams.evaluate.metrics import Rollout, aggregate, by_split, evaluate_rollout, joint_overrun
from ams.evaluate.table import render, table_rows

from .conftest import run_ams


def _rollout(frames=50, bodies=14, offset=(0.0, 0.0, 0.0), source="mocap", split="train",
             name="m"):
    rng = np.random.default_rng(0)
    ref = rng.normal(0, 0.3, (frames, bodies, 3))
    contacts = np.ones((frames, 2), dtype=bool)
    return Rollout(name, source, split, ref + np.asarray(offset), ref, contacts.copy(),
                   contacts, np.zeros((frames, 2, 3)))


def test_constant_offset_gives_global_error_only():
    m = evaluate_rollout(_rollout(offset=(0.06, 0.08, 0.0)))  # 10 cm
    assert m.success
    assert m.g_mpjpe_mm == pytest.approx(100.0)
    assert m.mpjpe_mm == pytest.approx(0.0, abs=1e-9)


def test_one_frame_beyond_half_a_metre_is_a_failure():
    r = _rollout()
    r.body_pos = r.body_pos.copy()
    r.body_pos[30] += [0.6, 0.0, 0.0]
    m = evaluate_rollout(r)
    assert not m.success and m.frames == 31  # counted up to the failure frame
    r.body_pos[30] -= [0.2, 0.0, 0.0]  # 0.4 m: still a success
    assert evaluate_rollout(r).success


def test_a_failure_says_whether_the_robot_drifted_or_fell():
    drifted = _rollout(offset=(0.45, 0.3, 0.0))  # upright, 0.54 m off: every body alike
    drifted.ref_body_pos[:, 0, 2] = drifted.body_pos[:, 0, 2] = 0.75
    assert evaluate_rollout(drifted).failure_cause == "drift"
    fallen = _rollout(frames=100)
    fallen.ref_body_pos[:, 0, 2] = 0.75
    fallen.body_pos = fallen.ref_body_pos.copy()
    fallen.body_pos[40:] += [0.6, 0.0, 0.0]  # pushed 0.6 m at frame 40 ...
    fallen.body_pos[70:, 0, 2] = 0.1  # ... and on the floor 0.6 s later
    m = evaluate_rollout(fallen)
    assert not m.success and m.frames == 41 and m.failure_cause == "fall"
    fallen.body_pos[70:, 0, 2] = 0.75
    fallen.body_pos[95:, 0, 2] = 0.1  # on the floor only 1.1 s later: a drift first
    assert evaluate_rollout(fallen).failure_cause == "drift"
    assert evaluate_rollout(_rollout()).failure_cause == ""


def test_the_joint_overrun_is_the_farthest_past_a_range_up_to_the_failure():
    limits = np.array([[-1.0, 1.0], [-0.5, 0.5]])
    joints = np.zeros((50, 2))
    joints[10, 1] = 0.58  # 0.08 past the upper stop
    joints[20, 0] = -1.03  # 0.03 past the lower one
    joints[40, 0] = 2.0  # past the failure frame: not counted
    r = _rollout()
    r.joint_overrun = joint_overrun(joints, limits)
    assert r.joint_overrun[[0, 10, 20]] == pytest.approx([0.0, 0.08, 0.03])
    r.body_pos = r.body_pos.copy()
    r.body_pos[30] += [0.6, 0.0, 0.0]
    assert evaluate_rollout(r).joint_overrun_rad == pytest.approx(0.08)
    r.body_pos[30] -= [0.6, 0.0, 0.0]
    assert evaluate_rollout(r).joint_overrun_rad == pytest.approx(1.0)


def test_sliding_foot_in_contact_gives_its_speed():
    r = _rollout()
    r.foot_vel[:, 0] = [0.2, 0.0, 0.0]  # left foot slides at 0.2 m/s in contact
    r.foot_vel[:, 1] = [0.12, 0.16, 0.0]  # right at 0.2 m/s diagonally
    assert evaluate_rollout(r).slippage_m_s == pytest.approx(0.2)
    r.contacts[:, :] = False  # feet in the air: their speed is not slippage
    r.foot_vel[:, :] = 5.0
    assert evaluate_rollout(r).slippage_m_s == 0.0


def test_contact_mismatch_counts_frames():
    r = _rollout(frames=40)
    r.contacts[:10, 1] = False
    assert evaluate_rollout(r).contact_mismatch_pct == pytest.approx(25.0)


def test_aggregates_weight_every_frame_and_split_by_source():
    short = _rollout(frames=10, offset=(0.1, 0, 0), name="a")
    long = _rollout(frames=30, offset=(0.2, 0, 0), source="synthetic", name="b")
    ood = _rollout(frames=10, offset=(0.3, 0, 0), split="ood", name="c")
    results = [evaluate_rollout(r) for r in (short, long, ood)]
    total = aggregate(results[:2])
    assert total["g_mpjpe_mm"] == pytest.approx((10 * 100 + 30 * 200) / 40)
    groups = by_split(results)
    assert set(groups) == {"mocap", "synthetic", "all", "ood"}
    assert groups["ood"]["g_mpjpe_mm"] == pytest.approx(300.0)
    assert groups["all"]["motions"] == 2


def _write_eval(folder, preset, g):
    folder.mkdir(parents=True)
    groups = {k: {"g_mpjpe_mm": g, "mpjpe_mm": g / 2, "success_pct": 100 - g / 10,
                  "contact_mismatch_pct": 1.0, "slippage_m_s": 0.03}
              for k in ("mocap", "synthetic", "all")}
    (folder / "metrics.json").write_text(json.dumps({"preset": preset, "groups": groups}))


def test_table_renders_from_saved_metrics_with_best_bold(tmp_path):
    _write_eval(tmp_path / "a", "ams", 50.0)
    _write_eval(tmp_path / "b", "no-as", 70.0)
    rendered = render(table_rows([tmp_path / "a", tmp_path / "b"]))
    lines = rendered["md"].splitlines()
    assert lines[2].startswith("| AMS (ours) | **50.00** | **25.00** | **95.00** |")
    assert "| AMS w/o Adaptive Sampling | 70.00 |" in lines[3]
    assert r"\textbf{50.00}" in rendered["tex"]
    assert rendered["csv"].splitlines()[1].startswith('"AMS (ours)",50,25,95')
    result = run_ams("table", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "t")
    assert result.returncode == 0 and "**50.00**" in result.stdout
    assert (tmp_path / "t" / "table.tex").exists()
    result = run_ams("table", tmp_path / "missing")
    assert result.returncode == 2 and "no metrics.json" in result.stderr


@pytest.mark.slow
def test_eval_writes_metrics_csv_and_rollouts_that_recompute(tmp_path, g1_23):
    import csv

    from ams.evaluate.run import evaluate_policy
    from ams.learn import session
    from ams.motion.library import Library
    from ams.task.motions import standing_reference

    lib = Library(tmp_path / "lib")
    lib.add(standing_reference(g1_23, 1.0))
    balance = standing_reference(g1_23, 1.2)
    balance.name, balance.source = "balance", "synthetic"
    lib.add(balance, "ood")
    lib.save()
    run = tmp_path / "run"
    session.new_teacher("ams", lib.root, run, num_envs=4, max_iterations=1).train()
    summary = evaluate_policy(run, lib.root, tmp_path / "eval", save_rollouts=True)
    assert set(summary["groups"]) == {"mocap", "all", "ood"}
    rows = list(csv.DictReader((tmp_path / "eval" / "per_motion.csv").open()))
    assert [r["name"] for r in rows] == ["balance", "standing"]
    for row in rows:
        with np.load(tmp_path / "eval" / "rollouts" / f"{row['name']}.npz") as data:
            again = evaluate_rollout(Rollout(row["name"], str(data["source"]),
                                             str(data["split"]), data["body_pos"],
                                             data["ref_body_pos"], data["contacts"],
                                             data["ref_contacts"], data["foot_vel"],
                                             fps=float(data["fps"]),
                                             joint_overrun=data["joint_overrun"]))
        assert again.g_mpjpe_mm == pytest.approx(float(row["g_mpjpe_mm"]))
        assert again.joint_overrun_rad == pytest.approx(float(row["joint_overrun_rad"]))
        assert again.frames == int(row["frames"])
        assert again.failure_cause == row["failure_cause"]


@pytest.mark.slow
def test_ablate_trains_evaluates_and_tabulates_each_row(tmp_path, g1_23):
    from ams.evaluate.ablate import run_ablation
    from ams.motion.library import Library
    from ams.task.motions import standing_reference

    lib = Library(tmp_path / "lib")
    lib.add(standing_reference(g1_23, 1.0))
    balance = standing_reference(g1_23, 1.0)
    balance.name, balance.source = "balance", "synthetic"
    lib.add(balance)
    lib.save()
    rendered = run_ablation(lib.root, tmp_path / "ablate", max_iterations=1,
                            presets=["ams", "no-adaptive"], num_envs=4, compile=False)
    lines = rendered["md"].splitlines()
    assert lines[2].startswith("| AMS (ours) |")
    assert lines[3].startswith("| AMS w/o Adaptive Learning (AS+ARS) |")
    assert (tmp_path / "ablate" / "ablation.png").stat().st_size > 1000
    assert (tmp_path / "ablate" / "table.tex").exists()
    # A finished row is not trained again.
    before = (tmp_path / "ablate" / "runs" / "ams" / "eval" / "metrics.json").stat().st_mtime
    run_ablation(lib.root, tmp_path / "ablate", max_iterations=1, presets=["ams"], num_envs=4)
    assert (tmp_path / "ablate" / "runs" / "ams" / "eval" / "metrics.json").stat().st_mtime \
        == before


def test_the_training_evaluation_stops_after_failures_with_the_same_metrics(g1_23):
    """The loop's frame-0 evaluation stops once every clip has ended or failed (and its
    cause can be judged): every metric is what the full rollout gives."""
    import torch

    from ams.evaluate.rollout import run_rollouts
    from ams.learn.config import train_config
    from ams.task.motions import standing_reference

    # Held by the reference's PD targets, the robot stands ~1.3 s: the 1-s clip is tracked
    # to its end, the two others are kicked over early.
    clips = [standing_reference(g1_23, s) for s in (1.0, 4.0, 6.0)]
    for i, clip in enumerate(clips):
        clip.name = f"clip{i}"
    kick = torch.tensor([0.0, 1.0, 1.0])[:, None]

    def make_policy(obs, n):
        signs = torch.sign(torch.randn(3, n, generator=torch.Generator().manual_seed(0)))
        return lambda o: kick * signs

    task = train_config().task
    full = run_rollouts(task, clips, ["train"] * 3, make_policy)
    short = run_rollouts(task, clips, ["train"] * 3, make_policy, stop_after_failure=True)
    for a, b in zip(full, short, strict=True):
        assert b.clip_frames == len(a.body_pos) == a.clip_frames
        assert evaluate_rollout(a) == evaluate_rollout(b)
    assert [evaluate_rollout(r).success for r in full] == [True, False, False]
    assert len(short[0].body_pos) == short[0].clip_frames  # the tracked clip is whole
    assert len(short[2].body_pos) < len(full[2].body_pos)  # the longest stopped early


def test_an_evaluation_from_rest_starts_each_clip_standing_still(g1_23):
    """`ams eval --start rest`: the clip's first pose with no velocity (where a deployed
    policy takes over), not the clip's moving first state: an arm swinging at 3 rad/s
    from frame 0 lags its reference from rest."""
    import torch

    from ams.evaluate.rollout import run_rollouts
    from ams.learn.config import train_config
    from ams.motion.clip import clip_from_joints

    frames = 25
    t = np.arange(frames)[:, None] / 50.0
    joints = np.tile(g1_23.default_joint_pos, (frames, 1))
    arm = g1_23.joint_names.index("left_shoulder_pitch_joint")
    joints[:, arm] -= 3.0 * t[:, 0]
    clip = clip_from_joints(g1_23, name="swing", fps=50.0,
                            root_pos=np.tile(g1_23.default_root_pos, (frames, 1)),
                            root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
                            joint_pos=joints)
    task = train_config().task

    def make_policy(obs, n):  # zero residual actions: PD targets are the clip's joints
        return lambda o: torch.zeros(1, n)

    lag = {}
    for at_rest in (False, True):
        rollout, = run_rollouts(task, [clip], ["train"], make_policy, at_rest=at_rest)
        lag[at_rest] = rollout.qpos[0, g1_23.qpos_adr[arm]] - joints[1, arm]  # after the first step
    # Moving from the start the arm keeps up within 0.01 rad (measured 0.008); from rest
    # it is ~0.057 behind (it swings −, so behind is +): a 20-ms step at 3 rad/s is 0.06.
    assert abs(lag[False]) < 0.02 and lag[True] > 0.04
    bad = run_ams("eval", "--policy", "nowhere", "--motions", "nowhere", "--out", "x",
                  "--start", "standing")
    assert bad.returncode == 2 and "--start must be one of exact, rest" in bad.stderr


def test_an_evaluation_reports_how_far_a_policy_drives_a_joint_past_its_stop(g1_23):
    """MuJoCo's joint limits give under load, a robot's stops do not (and the bridge's
    guard stops a policy 0.05 rad past): the rollout's overrun is the recorded joints'
    farthest excursion past the range."""
    import torch

    from ams.evaluate.rollout import run_rollouts
    from ams.learn.config import train_config
    from ams.motion.clip import clip_from_joints

    frames = 25
    clip = clip_from_joints(g1_23, name="stand", fps=50.0,
                            root_pos=np.tile(g1_23.default_root_pos, (frames, 1)),
                            root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
                            joint_pos=np.tile(g1_23.default_joint_pos, (frames, 1)))
    ankle = g1_23.joint_names.index("left_ankle_pitch_joint")
    overrun = {}
    # Residual actions: 10 drives the ankle's target far past; on the MJCF's soft stops and
    # on the stiff ones (`ams eval --limits stiff`, task.stiff_joint_limits).
    for push, stiff in ((0.0, False), (10.0, False), (10.0, True)):
        def make_policy(obs, n, push=push):
            action = torch.zeros(1, n)
            action[0, ankle] = push
            return lambda o: action
        task = dataclasses.replace(train_config().task, stiff_joint_limits=stiff)
        rollout, = run_rollouts(task, [clip], ["train"], make_policy)
        metrics = evaluate_rollout(rollout)
        overrun[push, stiff] = metrics.joint_overrun_rad
        q = rollout.qpos[:metrics.frames, g1_23.qpos_adr]
        low, high = g1_23.joint_limits[:, 0], g1_23.joint_limits[:, 1]
        assert overrun[push, stiff] == pytest.approx(
            max(0.0, (low - q).max(), (q - high).max()))
    # Measured: 0 standing, 0.12 rad past the ankle's upper stop pushed (the guard: 0.05),
    # 0.009 on the stiff stops.
    assert overrun[0.0, False] < 0.01 and overrun[10.0, False] > 0.05
    assert overrun[10.0, True] < 0.02
    bad = run_ams("eval", "--policy", "nowhere", "--motions", "nowhere", "--out", "x",
                  "--limits", "hard")
    assert bad.returncode == 2 and "--limits must be one of trained, soft, stiff" in bad.stderr


@pytest.mark.parametrize("source", ["synthetic", "mocap"])
def test_no_termination_rule_fires_in_an_evaluation(g1_23, source):
    """The judged task ends no episode early, whatever the rule's default: a robot dropped
    from 0.3 m under its reference (every height rule of the training task fires) keeps
    its rollout, so the paper's rule judges what it did rather than a reset to the
    reference. The training task's rules do fire on the same steps."""
    import torch

    from ams.evaluate.rollout import evaluation_task
    from ams.motion.clip import clip_from_joints
    from ams.task.config import TaskConfig
    from ams.task.env import TrackingEnv
    from ams.task.terminations import RULES

    frames = 60
    root = np.tile(g1_23.default_root_pos, (frames, 1)) + [0.0, 0.0, 0.3]
    clip = clip_from_joints(g1_23, name="aloft", fps=50.0, root_pos=root,
                            root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
                            joint_pos=np.tile(g1_23.default_joint_pos, (frames, 1)),
                            source=source)
    fired = {}
    for name, task in (("training", TaskConfig()), ("evaluation",
                                                    evaluation_task(TaskConfig(), False))):
        env = TrackingEnv(task, g1_23, [clip], 2)
        ids = torch.arange(2)
        env.reset_to(ids, torch.zeros_like(ids), torch.zeros_like(ids))
        rules, dones = set(), False
        for _ in range(40):
            _, _, done, info = env.step(torch.zeros(2, env.num_actions))
            rules |= {rule for rule in RULES if bool(info.terminations[rule].any())}
            dones = dones or bool(done.any())
        fired[name] = (rules, dones)
        env.close()
    assert fired["training"][1] and "end_effector_height" in fired["training"][0]
    assert fired["evaluation"] == (set(), False)
