"""PPO teacher and DAgger student runs at the smallest useful size."""

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from rsl_rl.modules.normalization import EmpiricalNormalization

from ams.errors import AmsError
from ams.evaluate.policy import Policy
from ams.learn import session
from ams.learn.curriculum import TerminationCurriculum
from ams.learn.normalization import TwoPassNormalization
from ams.learn.policy_average import AVERAGE_KEY
from ams.learn.rundir import RunDir
from ams.learn.split_act import split_act
from ams.motion.library import Library
from ams.task.motions import standing_reference

from .conftest import run_ams

pytestmark = pytest.mark.slow  # real PPO/DAgger runs and CLI subprocesses


@pytest.fixture(scope="module")
def library(tmp_path_factory, g1_23):
    root = tmp_path_factory.mktemp("lib")
    lib = Library(root)
    lib.add(standing_reference(g1_23, 2.0))
    balance = standing_reference(g1_23, 1.5)
    balance.name, balance.source, balance.support_foot = "balance", "synthetic", "left"
    lib.add(balance)
    lib.save()
    return root


def _small(**extra):
    return {"num_envs": 4, "max_iterations": 2, "seed": 3, **extra}


def _teacher(**extra):
    return _small(compile=False, **extra)  # a 2-iteration run does not repay compiling


def _interrupt_at(stop: int):
    """A progress callback that presses Ctrl-C after iteration ``stop``."""
    def interrupt(iteration, logs):
        if iteration == stop:
            raise KeyboardInterrupt
    return interrupt


@pytest.fixture(scope="module")
def teacher_run(library, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "teacher"
    trainer = session.new_teacher("ams", library, out, **_teacher())
    trainer.cfg.save_interval = 1
    trainer.cfg.adaptive_sampling.interval = 1
    trainer.cfg.reward_shaping.interval = 1
    trainer.cfg.termination_curriculum = TerminationCurriculum(start_scale=2.0, iterations=2)
    assert trainer.train() == "max_iterations"
    return out


def test_termination_curriculum_widens_thresholds_then_reaches_the_tasks(teacher_run):
    rows = [json.loads(line) for line in (teacher_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["Curriculum/termination_scale"] for r in rows] == [2.0, 1.5]
    assert TerminationCurriculum(2.0, 600).scale(10_000) == 1.0


def test_ppo_iterations_write_losses_checkpoints_and_events(teacher_run):
    rows = [json.loads(line) for line in (teacher_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    for row in rows:
        for key in ("Loss/value", "Loss/surrogate", "Reward/total", "Reward/body_pos",
                    "Adaptive/sampling_entropy", "Sigma/body_pos_mean", "Perf/steps_per_s"):
            assert math.isfinite(row[key]), key
    assert (teacher_run / "checkpoints" / "model_000002.pt").exists()
    assert list((teacher_run / "tensorboard").glob("events.out.tfevents.*"))
    config = json.loads((teacher_run / "config.json").read_text())
    assert config["kind"] == "teacher" and config["train"]["preset"] == "ams"
    adaptive = json.loads((teacher_run / "adaptive_state.json").read_text())
    assert sum(m["sampling_prob"] for m in adaptive["motions"]) == pytest.approx(1.0)


def test_resume_continues_iterations_and_adaptive_state(teacher_run, tmp_path):
    state = RunDir(teacher_run).load_checkpoint()
    trainer = session.resume(teacher_run, max_iterations=3)
    assert trainer.iteration == 2
    torch.testing.assert_close(trainer.env.adaptive.sampling_probs, state["sampling_probs"])
    for key, table in state["sigma"].items():
        torch.testing.assert_close(trainer.env.adaptive.sigma[key], table)
    assert trainer.alg.learning_rate == state["learning_rate"]
    normaliser = trainer.alg.get_policy().obs_normalizer
    saved = state["algorithm"]["actor_state_dict"]
    torch.testing.assert_close(normaliser._mean, saved["obs_normalizer._mean"])
    assert trainer.train() == "max_iterations" and trainer.iteration == 3


def _transition_of(alg, obs, split: bool) -> dict:
    """What one act leaves for the update, from the same random state: rsl-rl's whole
    ``act``, or ``split_act`` with its rest called (as the physics step does)."""
    torch.manual_seed(11)
    with torch.no_grad():
        if split:
            _, rest = split_act(alg, obs)
            rest()
        else:
            alg.act(obs)
    stored = dict(vars(alg.transition))
    alg.transition.clear()
    return stored


def _assert_same_transition(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(b[key], value, rtol=0, atol=0, msg=key)
        elif isinstance(value, tuple) and value and isinstance(value[0], torch.Tensor):
            for x, y in zip(value, b[key], strict=True):
                torch.testing.assert_close(y, x, rtol=0, atol=0, msg=key)
        elif key == "observations":
            assert value is b[key]
        else:
            assert value == b[key], key


@pytest.fixture(scope="module")
def fresh_pair(library, teacher_run, tmp_path_factory):
    """A new PPO teacher and a new DAgger student, not yet trained."""
    root = tmp_path_factory.mktemp("fresh")
    return (session.new_teacher("ams", library, root / "t", **_teacher()),
            session.new_student(teacher_run, root / "s", **_small()))


def test_split_act_stores_what_rsl_rls_act_stores(fresh_pair):
    """The trainer acts in two halves (the action, then the value or the teacher's label
    beside the physics): PPO's and DAgger's updates must read the transition rsl-rl's own
    ``act`` stores, bit for bit."""
    teacher, student = fresh_pair
    for trainer, filled in ((teacher, ("values", "actions_log_prob", "distribution_params")),
                            (student, ("privileged_actions",))):
        obs = trainer.venv.get_observations()
        whole = _transition_of(trainer.alg, obs, split=False)
        halves = _transition_of(trainer.alg, obs, split=True)
        assert all(whole[key] is not None for key in filled)
        _assert_same_transition(whole, halves)


def test_the_models_normalise_with_the_two_pass_variance(fresh_pair):
    teacher, student = fresh_pair
    for model in (teacher.alg.actor, teacher.alg.critic, student.alg.student):
        normalisers = [m for m in model.modules() if isinstance(m, EmpiricalNormalization)]
        assert normalisers and all(type(m) is TwoPassNormalization for m in normalisers)


def test_ctrl_c_saves_a_checkpoint(library, tmp_path):
    trainer = session.new_teacher("no-adaptive", library, tmp_path / "run", **_teacher(
        max_iterations=50))
    assert trainer.train(_interrupt_at(1)) == "interrupted"
    assert RunDir(tmp_path / "run").load_checkpoint()["iteration"] == 1


def test_dagger_loss_falls_on_a_fixed_batch(teacher_run, tmp_path):
    student = session.new_student(teacher_run, tmp_path / "student", **_small())
    alg, venv = student.alg, student.venv
    batch, obs = [], venv.get_observations()
    with torch.no_grad():
        for _ in range(student.cfg.ppo.num_steps_per_env):
            batch.append(obs)
            obs, *_ = venv.step(alg.act(obs))
    losses = []
    for _ in range(8):
        with torch.no_grad():
            for obs in batch:
                alg.act(obs)
                alg.process_env_step(obs, torch.zeros(4), torch.zeros(4, dtype=torch.long), {})
        losses.append(alg.update()["behavior"])
    assert losses[-1] < 0.5 * losses[0], losses


def test_distill_settings_set_the_optimiser_steps_per_rollout(teacher_run, tmp_path):
    """rsl-rl's one optimiser step per rollout (``distill_gradient_length=null``), and the
    default passes × 24/4 steps; ``--set`` reaches the run's config."""
    def steps_in_one_update(student) -> int:
        alg, venv = student.alg, student.venv
        obs = venv.get_observations()
        with torch.no_grad():
            for _ in range(student.cfg.ppo.num_steps_per_env):
                obs, rewards, dones, extras = venv.step(alg.act(obs))
                alg.process_env_step(obs, rewards, dones, extras)
        alg.update()
        state = alg.optimizer.state_dict()["state"]
        student.env.close()
        return int(next(iter(state.values()))["step"])

    one = session.new_student(teacher_run, tmp_path / "s1", settings=[
        "distill_epochs=1", "distill_gradient_length=null"], **_small())
    train = RunDir(tmp_path / "s1").read_config()["train"]
    assert (train["distill_epochs"], train["distill_gradient_length"]) == (1, None)
    assert steps_in_one_update(one) == 1
    student = session.new_student(teacher_run, tmp_path / "s2", **_small())
    assert student.cfg.distill_epochs == 4
    assert steps_in_one_update(student) == 4 * student.cfg.ppo.num_steps_per_env // 4
    with pytest.raises(AmsError, match="must be at least 1"):
        session.new_student(teacher_run, tmp_path / "s0", settings=["distill_epochs=0"],
                            **_small())
    assert not (tmp_path / "s0").exists()


def _layer_widths(model: torch.nn.Module) -> list[int]:
    return [m.out_features for m in model.modules() if isinstance(m, torch.nn.Linear)]


def test_a_student_has_its_own_size_and_todays_distill_settings(teacher_run, tmp_path):
    """The student's MLP is ``student_hidden_dims`` whatever the teacher's, in training and
    when evaluation rebuilds it; DAgger's settings are today's defaults, not those recorded
    in the teacher's config.json; a student saved before it had its own size is rebuilt at
    its teacher's."""
    import shutil

    from ams.learn.config import TrainConfig, config_from_run

    teacher = tmp_path / "teacher"
    shutil.copytree(teacher_run, teacher)
    meta = json.loads((teacher / "config.json").read_text())
    meta["train"]["distill_epochs"] = 1  # as a teacher of another day recorded it
    (teacher / "config.json").write_text(json.dumps(meta))
    student = session.new_student(teacher, tmp_path / "s", settings=[
        "student_hidden_dims=[32,16]"], **_small(max_iterations=1))
    assert student.cfg.distill_epochs == TrainConfig().distill_epochs != 1
    teacher_widths = _layer_widths(student.alg.teacher)
    assert _layer_widths(student.alg.student) == [32, 16, student.env.num_actions]
    assert teacher_widths[:-1] == list(student.cfg.ppo.hidden_dims) != [32, 16]
    student.train()
    obs = student.venv.get_observations().to_dict()
    policy = Policy(tmp_path / "s", obs, student.env.num_actions)
    assert _layer_widths(policy.model) == [32, 16, student.env.num_actions]
    saved = RunDir(tmp_path / "s").read_config()
    del saved["train"]["student_hidden_dims"]  # a student of an earlier version
    assert config_from_run(saved, tmp_path).student_hidden_dims == \
        tuple(saved["train"]["ppo"]["hidden_dims"])


def test_the_students_rate_falls_only_by_its_own_factor(teacher_run, tmp_path):
    """``distill_final_lr_factor`` lowers DAgger's rate linearly over the budget; the
    teacher's ``ppo.final_lr_factor`` (0.1 in the laptop budget) never does."""
    def rates(name: str, settings: list[str]) -> list[float]:
        session.new_student(teacher_run, tmp_path / name, settings=settings,
                            **_small()).train()
        rows = (tmp_path / name / "metrics.jsonl").read_text().splitlines()
        return [json.loads(r)["Policy/learning_rate"] for r in rows]

    base = session.TrainConfig().distill_learning_rate
    assert rates("constant", []) == pytest.approx([base, base])
    assert rates("falling", ["distill_final_lr_factor=0.5"]) == pytest.approx(
        [base, base * (1 - 0.5 * 0.5)])
    with pytest.raises(AmsError, match="distill_final_lr_factor"):
        session.new_student(teacher_run, tmp_path / "bad",
                            settings=["distill_final_lr_factor=2"], **_small())


def test_a_noisy_student_sees_measurement_noise_only_on_what_a_robot_measures(teacher_run,
                                                                              tmp_path):
    """``task.observations.student_noise``: the student's observation moves within the
    scaled widths on the measured entries only; the teacher's labels and what the clip
    alone gives are untouched."""
    from ams.deploy.layout import noise_widths, student_layout

    settings = ["task.observations.student_base_state=true"]
    clean = session.new_student(teacher_run, tmp_path / "clean", settings=settings, **_small())
    noisy = session.new_student(teacher_run, tmp_path / "noisy", **_small(), settings=[
        *settings, "task.observations.student_noise=2.0"])
    o = noisy.cfg.task.observations
    widths = 2.0 * torch.tensor(noise_widths(student_layout(
        noisy.env.num_actions, o.history, o.student_future_steps, o.student_base_state)))
    a, b = clean.venv.get_observations(), noisy.venv.get_observations()
    assert torch.equal(a["teacher"], b["teacher"])
    moved = (b["student"] - a["student"]).abs()
    assert moved.shape[1] == len(widths)
    assert torch.all(moved <= widths + 1e-5)
    assert torch.all(moved[:, widths == 0] < 1e-6)
    assert 0.4 < float((moved[:, widths > 0] / widths[widths > 0]).mean()) < 0.6  # |U(-1, 1)|
    # DAgger reads both groups, and its rollout stores both.
    assert set(noisy.alg.storage.observations.keys()) == {"student", "teacher"}
    for student in (clean, noisy):
        student.env.close()


def test_a_noisy_teacher_sees_noise_on_its_measured_entries_only(library, tmp_path):
    """``task.observations.teacher_noise``: proprioception, the reference anchor relative to
    the robot and the root velocity move; the clip's own terms and the simulator's
    privileged ones (body poses, contact forces, randomisation) do not."""
    from ams.task.observations import teacher_noise_widths

    clean = session.new_teacher("ams", library, tmp_path / "clean", **_teacher())
    noisy = session.new_teacher("ams", library, tmp_path / "noisy", **_teacher(
        settings=["task.observations.teacher_noise=1.0"]))
    env = noisy.env
    widths = teacher_noise_widths(*env.teacher_dims)
    a, b = clean.venv.get_observations(), noisy.venv.get_observations()
    moved = (b["teacher"] - a["teacher"]).abs()
    assert moved.shape[1] == len(widths) == env.teacher_obs_size
    assert torch.all(moved <= widths + 1e-5) and torch.all(moved[:, widths == 0] < 1e-6)
    assert 0.4 < float((moved[:, widths > 0] / widths[widths > 0]).mean()) < 0.6
    j = env.num_actions
    assert widths[:j].eq(0.01).all() and widths[2 * j + 6:3 * j + 6].eq(0).all()  # actions
    # PPO reads the teacher's observations alone: the student's never reach its rollout.
    assert list(b.keys()) == list(noisy.alg.storage.observations.keys()) == ["teacher"]
    for trainer in (clean, noisy):
        trainer.env.close()


def test_an_estimate_error_wanders_on_the_base_state_only_and_restarts_at_zero():
    """``student_estimate_error``: the base-state entries (the layout's last six) carry an
    Ornstein-Uhlenbeck error with the table's deviation and time constant, zero for an
    episode that just started."""
    from ams.deploy.layout import ESTIMATE_ERROR, estimate_error_columns, student_layout
    from ams.learn.vecenv import EstimateDrift

    layout = student_layout(23, 5, (1, 2), base_state=True)
    columns, sigma, tau = estimate_error_columns(layout)
    size = sum(t["size"] * t["history"] for t in layout)
    assert columns == list(range(size - 6, size))
    assert sigma == [ESTIMATE_ERROR["ref_anchor_pos_b"][0]] * 3 + \
        [ESTIMATE_ERROR["base_lin_vel"][0]] * 3
    drift = EstimateDrift(columns, torch.tensor(sigma), torch.tensor(tau), 0.02, 2000)
    generator = torch.Generator().manual_seed(0)
    never = torch.zeros(2000, dtype=torch.bool)
    steps = []
    for _ in range(500):  # 10 s: many time constants
        drift.advance(generator, never)
        steps.append(drift.error.clone())
    torch.testing.assert_close(drift.error.std(0), torch.tensor(sigma), rtol=0.1, atol=0.0)
    lag = 25  # 0.5 s: the position error barely moves, the velocity error has forgotten
    corr = (steps[-1] * steps[-1 - lag]).mean(0) / (steps[-1].std(0) * steps[-1 - lag].std(0))
    assert corr[:3].min() > 0.7 and corr[3:].abs().max() < 0.3
    obs = torch.zeros(2000, size)
    moved = drift.apply(obs)
    assert torch.all(moved[:, :size - 6] == 0) and torch.all(moved[:, size - 6:] != 0)
    restarted = torch.arange(2000) < 10
    drift.advance(generator, restarted)
    assert torch.all(drift.error[:10] == 0) and torch.all(drift.error[10:] != 0)


def test_cli_errors_are_one_line(library, tmp_path):
    result = run_ams("train", "--motions", library, "--out", tmp_path / "r", "--preset", "best")
    assert result.returncode == 2 and "unknown preset 'best'" in result.stderr
    result = run_ams("train", "--resume", tmp_path / "nothing")
    assert result.returncode == 2 and "not a run folder" in result.stderr
    result = run_ams("distill", "--teacher", library, "--out", tmp_path / "s")
    assert result.returncode == 2 and "not a run folder" in result.stderr


def test_sigterm_stops_ams_train_with_a_checkpoint(library, tmp_path):
    """kill / timeout / a scheduler's preemption: the run saves where it is, as on Ctrl-C."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "ams.cli", "train", "--motions",
                             str(library), "--out", str(run), "--num-envs", "4",
                             "--max-iterations", "100000", "--no-compile"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    metrics = run / "metrics.jsonl"
    deadline = time.monotonic() + 240
    while not (metrics.exists() and metrics.read_text().strip()) and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "stopped (interrupted)" in out
    assert RunDir(run).load_checkpoint()["iteration"] >= 1


def test_a_run_stopped_before_its_first_iteration_still_saves(library, tmp_path):
    trainer = session.new_teacher("ams", library, tmp_path / "run", **_teacher(max_iterations=0))
    assert trainer.train() == "max_iterations"
    assert RunDir(tmp_path / "run").load_checkpoint()["iteration"] == 0


def test_the_logged_frame_zero_curve_is_what_ams_eval_reports(library, tmp_path):
    """Eval/* in metrics.jsonl is the paper's metric of the very checkpoint saved then."""
    from ams.evaluate.curve import FrameZeroEvaluator
    from ams.evaluate.run import evaluate_policy

    trainer = session.new_teacher("ams", library, tmp_path / "run", **_teacher(
        max_iterations=1))
    trainer.cfg.eval_interval = 1
    assert trainer.train(evaluate=FrameZeroEvaluator(trainer.cfg.task, trainer.clips)) \
        == "max_iterations"
    row = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[-1])
    summary = evaluate_policy(tmp_path / "run", library, tmp_path / "eval")
    assert row["Eval/success_pct"] == summary["groups"]["all"]["success_pct"]
    assert row["Eval/g_mpjpe_mm"] == pytest.approx(summary["groups"]["all"]["g_mpjpe_mm"],
                                                   rel=1e-6)
    assert 0.0 < row["Eval/frames_tracked_pct"] <= 100.0
    assert row["Perf/eval_s"] > 0.0  # its cost, beside the iteration's


def test_the_final_policy_is_evaluated_off_the_interval(library, tmp_path):
    """A run whose end falls between two evaluations still scores its last policy."""
    from ams.evaluate.curve import FrameZeroEvaluator

    trainer = session.new_teacher("ams", library, tmp_path / "run", **_teacher(
        max_iterations=3, eval_interval=2))
    trainer.train(evaluate=FrameZeroEvaluator(trainer.cfg.task, trainer.clips))
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").open()]
    assert [r["iteration"] for r in rows if "Eval/success_pct" in r] == [2, 3]
    # The per-clip map of the run folder is those evaluations, clip by clip.
    from ams.learn.curves import per_clip_frames

    names, iterations, frames = per_clip_frames(rows)
    assert names == sorted(trainer.motion_names) and iterations.tolist() == [2, 3]
    assert frames[:, 1].tolist() == [rows[-1][f"EvalMotion/{n}_tracked_pct"] for n in names]
    assert (tmp_path / "run" / "evaluation_per_clip.png").stat().st_size > 1000
    # Under a time limit, the iteration foreseen as the last is evaluated and ends the run
    # (the wall clock decides whether it is foreseen at all, so only this is certain).
    timed = session.new_teacher("ams", library, tmp_path / "timed", **_teacher(
        max_iterations=10_000, time_limit_min=0.05, eval_interval=1000))
    assert timed.train(evaluate=FrameZeroEvaluator(timed.cfg.task, timed.clips)) \
        == "time_limit"
    rows = [json.loads(line) for line in (tmp_path / "timed" / "metrics.jsonl").open()]
    scored = [r["iteration"] for r in rows if "Eval/success_pct" in r]
    assert scored in ([], [rows[-1]["iteration"]])


# From 1/2 each: glide ×γ_fail = 0.75 against stand's 0.5 -> 0.6 / 0.4. From the frames
# prior (20 and 100 frames, p_min = 0.1): 1/6 and 5/6 -> 1.25 against 1/6 -> 0.882 / 0.118.
@pytest.mark.parametrize("initial, start, after", [("uniform", 0.5, 0.6),
                                                   ("frames", 5 / 6, 1.25 / (1.25 + 1 / 6))])
def test_adaptive_sampling_follows_the_frame_zero_evaluation(g1_23, tmp_path, initial,
                                                             start, after):
    """The paper judges motions by evaluation: a clip that falls from frame 0 gains
    probability over one tracked to its end, whatever the training episodes say."""
    from ams.evaluate.curve import FrameZeroEvaluator
    from ams.learn.config import train_config
    from ams.learn.train import Trainer
    from ams.motion.clip import clip_from_joints

    stand = standing_reference(g1_23, 0.4)  # too short to fall in
    stand.name = "stand"
    frames = 100  # 2 s of the root gliding away at 1 m/s: no robot keeps within 0.5 m
    root = g1_23.default_root_pos + np.outer(np.arange(frames) / 50.0, [1.0, 0.0, 0.0])
    glide = clip_from_joints(g1_23, name="glide", fps=50.0, root_pos=root,
                             root_quat=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
                             joint_pos=np.tile(g1_23.default_joint_pos, (frames, 1)))
    cfg = train_config("ams", "laptop", **_teacher(max_iterations=1))
    cfg.eval_interval = 1
    assert cfg.adaptive_sampling is not None
    cfg.adaptive_sampling.initial, cfg.adaptive_sampling.min_prob_factor = initial, 0.2
    trainer = Trainer(cfg, [stand, glide], tmp_path / "run")
    glide_index = trainer.motion_names.index("glide")
    assert float(trainer.env.adaptive.sampling_probs[glide_index]) == pytest.approx(start)
    assert trainer.train(evaluate=FrameZeroEvaluator(cfg.task, trainer.clips)) \
        == "max_iterations"
    row = json.loads((tmp_path / "run" / "sampling_history.jsonl").read_text().splitlines()[-1])
    probs = dict(zip(row["motions"], row["probs"], strict=True))
    assert row["iteration"] == 1 and probs["glide"] == pytest.approx(after, abs=1e-6)
    assert probs["stand"] == pytest.approx(1 - after, abs=1e-6)


def _rows(run) -> list[dict]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if not k.startswith("Perf/")} for r in rows]


def test_a_stopped_and_resumed_run_matches_the_uninterrupted_one(library, tmp_path):
    """Every logged value of iterations 3-4 is identical whether or not the run stopped
    (without a time limit, whose minutes would move the learning-rate schedule), with the
    adaptive-sampling state a relapse needs (refail_share) carried across the stop."""
    untimed = ["time_limit_min=null", "adaptive_sampling.rank_within_source=true",
               "adaptive_sampling.refail_share=1.0"]
    whole = session.new_teacher("ams", library, tmp_path / "whole", **_teacher(
        max_iterations=4, settings=untimed))
    whole.cfg.adaptive_sampling.interval = 1
    assert whole.train() == "max_iterations"
    parts = session.new_teacher("ams", library, tmp_path / "parts", **_teacher(
        max_iterations=4, settings=untimed))
    parts.cfg.adaptive_sampling.interval = 1
    # Ctrl-C, not a smaller --max-iterations: the run's budget (and any schedule) unchanged.
    assert parts.train(_interrupt_at(2)) == "interrupted"
    # A crash after iteration 2's checkpoint left a row of iteration 3 behind: it goes.
    with open(tmp_path / "parts" / "metrics.jsonl", "a") as handle:
        handle.write(json.dumps({"iteration": 3, "Reward/total": -1.0}) + "\n{\"iter")
    resumed = session.resume(tmp_path / "parts")
    resumed.cfg.adaptive_sampling.interval = 1
    assert resumed.train() == "max_iterations"
    assert _rows(tmp_path / "parts") == _rows(tmp_path / "whole")
    ends = [RunDir(tmp_path / r).load_checkpoint()[AVERAGE_KEY] for r in ("parts", "whole")]
    assert ends[0]["updates"] == ends[1]["updates"] == 4  # the averaged policy resumed too
    assert all(torch.equal(ends[0]["policy"][k], ends[1]["policy"][k]) for k in ends[1]["policy"])


def test_the_learning_rate_falls_linearly_over_the_budget_and_resumes(library, tmp_path):
    """With ppo.final_lr_factor the fixed rate falls from its value to that fraction of it
    over max_iterations; a run stopped half-way goes on where the schedule was."""
    # No time limit: its minutes would move the rate too (Trainer.progress).
    options = _teacher(max_iterations=4, settings=["ppo.final_lr_factor=0.1",
                                                   "time_limit_min=null"])
    trainer = session.new_teacher("ams", library, tmp_path / "run", **options)
    assert trainer.train(_interrupt_at(2)) == "interrupted"
    resumed = session.resume(tmp_path / "run")
    assert resumed.train() == "max_iterations"
    rates = [r["Policy/learning_rate"] for r in _rows(tmp_path / "run")]
    base = resumed.cfg.ppo.learning_rate
    assert rates == pytest.approx([base * (1 - 0.9 * k / 4) for k in range(4)])
    assert resumed.alg.optimizer.param_groups[0]["lr"] == pytest.approx(rates[-1])
    with pytest.raises(AmsError, match="final_lr_factor"):
        session.new_teacher("ams", library, tmp_path / "bad", **_teacher(
            settings=["ppo.final_lr_factor=0.1", "ppo.schedule=adaptive"]))


def test_a_resumed_run_counts_the_minutes_it_already_trained(library, tmp_path):
    """--time-limit is the run's whole training time, as --max-iterations is its whole
    count: resuming a run that used its minutes trains no further unless given more."""
    trainer = session.new_teacher("no-adaptive", library, tmp_path / "run", **_teacher(
        max_iterations=10_000, time_limit_min=0.04))
    assert trainer.train() == "time_limit"
    done = trainer.iteration
    spent = RunDir(tmp_path / "run").load_checkpoint()["trained_s"]
    assert done >= 1 and spent >= 2.4
    again = session.resume(tmp_path / "run")
    assert again.train() == "time_limit" and again.iteration == done
    more = session.resume(tmp_path / "run", time_limit=(spent + 2.0) / 60)
    assert more.train() == "time_limit" and more.iteration > done


def test_a_run_killed_before_its_first_checkpoint_resumes_from_the_start(library, tmp_path):
    trainer = session.new_teacher("ams", library, tmp_path / "run", **_teacher(
        max_iterations=1))
    trainer.env.close()  # killed: a config, no checkpoint, a temporary file half-written
    (tmp_path / "run" / "checkpoints").mkdir(parents=True, exist_ok=True)
    (tmp_path / "run" / "checkpoints" / ".latest.pt.abc.tmp").write_bytes(b"half")
    again = session.resume(tmp_path / "run")
    assert again.iteration == 0
    assert not list((tmp_path / "run" / "checkpoints").glob("*.tmp"))
    assert again.train() == "max_iterations" and again.iteration == 1


def test_bench_train_splits_an_iteration_against_bare_physics() -> None:
    result = run_ams("bench", "train", "--json", "--num-envs", "4", "--rounds", "2",
                     "--warmup", "1", "--no-compile")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["num_envs"] == 4 and data["rounds"] == 2 and data["motions"] == "standing"
    assert data["train_env_steps_per_s"] > 0 and data["physics_env_steps_per_s"] > 0
    assert data["ratio"] > 0 and data["physics_in_loop_factor"] > 0
    assert data["physics_step_factor"] > 0 and data["replayed_to_held_factor"] > 0
    assert data["ratio_held_targets"] > 0 and data["physics_held_targets_env_steps_per_s"] > 0
    shares = data["shares"]
    assert set(shares) == {"physics", "task", "policy", "update", "other"}
    assert all(shares[k] > 0 for k in ("physics", "task", "policy", "update"))
    assert abs(sum(shares.values()) - 1.0) < 0.01
    assert 0 < data["policy_beside_physics_share"] < shares["physics"]  # the critic, beside


@pytest.mark.parametrize("mode", ["augment", "loss"])
def test_mirror_symmetry_trains_and_logs_its_loss(library, tmp_path, mode):
    trainer = session.new_teacher("ams", library, tmp_path / mode, symmetry=mode, **_teacher())
    assert trainer.cfg.ppo.symmetry == mode
    assert trainer.train() == "max_iterations"
    rows = [json.loads(line) for line in (tmp_path / mode / "metrics.jsonl").open()]
    assert all(math.isfinite(r["Loss/symmetry"]) for r in rows)



def test_the_best_frame_zero_policy_is_kept_and_evaluated(library, tmp_path):
    from ams.evaluate.curve import FrameZeroEvaluator

    trainer = session.new_teacher("ams", library, tmp_path / "run", **_teacher(
        max_iterations=3, eval_interval=1))
    trainer.train(None, FrameZeroEvaluator(trainer.cfg.task, trainer.clips))
    best = RunDir(tmp_path / "run").best_score()
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").open()]
    scores = [(r["Eval/success_pct"], r["Eval/frames_tracked_pct"]) for r in rows]
    first_best = scores.index(max(scores)) + 1  # the first iteration reaching the best score
    assert best["iteration"] == first_best
    assert (best["success_pct"], best["frames_tracked_pct"]) == max(scores)
    result = run_ams("eval", "--policy", tmp_path / "run", "--motions", library, "--out",
                     tmp_path / "ev", "--checkpoint", "best")
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert metrics["checkpoint"] == "best" and metrics["iteration"] == first_best
    assert metrics["groups"]["all"]["success_pct"] == best["success_pct"]
    # A student distilled from the best teacher, not the last, and resumed from the same.
    student = session.new_student(tmp_path / "run", tmp_path / "student",
                                  teacher_checkpoint="best", **_small(max_iterations=1))
    meta = RunDir(tmp_path / "student").read_config()
    assert meta["teacher_iteration"] == first_best and meta["teacher_checkpoint"] == "best"
    student.train()
    resumed = session.resume(tmp_path / "student", max_iterations=2)
    assert resumed.iteration == 1 and resumed.train() == "max_iterations"


def test_eval_of_a_run_without_a_best_checkpoint_is_one_line(teacher_run, library, tmp_path):
    result = run_ams("eval", "--policy", teacher_run, "--motions", library, "--out",
                     tmp_path / "ev", "--checkpoint", "best")
    assert result.returncode == 2 and "no best checkpoint" in result.stderr
    assert not (tmp_path / "ev").exists()


def test_set_overrides_reach_the_run_config_and_the_policy(library, tmp_path):
    result = run_ams("train", "--motions", library, "--out", tmp_path / "run", "--num-envs",
                     "4", "--max-iterations", "1", "--no-compile", "--set",
                     "ppo.init_std=0.3", "--set", "task.rewards.body_pos.weight=2")
    assert result.returncode == 0, result.stderr
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["train"]
    assert saved["ppo"]["init_std"] == 0.3
    weights = {r["name"]: r["weight"] for r in saved["task"]["rewards"]}
    assert weights["body_pos"] == 2.0 and weights["body_ori"] == 1.0
    first = json.loads((tmp_path / "run" / "metrics.jsonl").open().readline())
    assert first["Policy/action_std"] == pytest.approx(0.3, rel=0.05)


def test_eval_takes_a_checkpoint_by_iteration(teacher_run, library, tmp_path):
    result = run_ams("eval", "--policy", teacher_run, "--motions", library, "--out",
                     tmp_path / "ev", "--checkpoint", "1")
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "ev" / "metrics.json").read_text())["iteration"] == 1
    result = run_ams("eval", "--policy", teacher_run, "--motions", library, "--out",
                     tmp_path / "ev2", "--checkpoint", "7")
    assert result.returncode == 2 and "saved: 1, 2" in result.stderr
    assert not (tmp_path / "ev2").exists()


def _one_update(library, out, mixed: bool, seed: int = 3) -> dict[str, torch.Tensor]:
    """The actor's weights before and after one PPO iteration (the same rollout for any
    ``mixed``: acting stays float32)."""
    trainer = session.new_teacher("ams", library, out, settings=[
        f"ppo.mixed_precision={str(mixed).lower()}"], **_teacher(seed=seed, max_iterations=1))
    assert trainer.alg.use_mixed_precision is mixed
    weights = dict(trainer.alg.actor.named_parameters())  # not the normaliser's statistics
    before = {k: v.detach().clone() for k, v in weights.items()}
    trainer.iterate()
    assert all(v.dtype == torch.float32 for v in weights.values())  # float32 master weights
    trainer.env.close()
    return {k: (weights[k].detach() - before[k]).flatten() for k in before}


def test_a_bfloat16_update_moves_the_policy_as_the_float32_one(library, tmp_path):
    """rsl-rl's mixed precision changes only the arithmetic of the update: from the same
    rollout its step points where the float32 step points, far closer than a step from
    another rollout does."""
    full = _one_update(library, tmp_path / "fp32", mixed=False)
    half = _one_update(library, tmp_path / "bf16", mixed=True)
    other = _one_update(library, tmp_path / "other", mixed=False, seed=4)
    flat = {name: torch.cat(list(d.values())) for name, d in
            (("full", full), ("half", half), ("other", other))}
    assert all(torch.isfinite(v).all() for v in flat.values())

    def cosine(a, b):
        return float(torch.nn.functional.cosine_similarity(flat[a], flat[b], dim=0))

    assert cosine("full", "half") > 0.9
    assert cosine("full", "half") > cosine("full", "other") + 0.2


def test_the_deployable_policy_is_the_weight_average(teacher_run, tmp_path):
    """ams eval, ams export and the student's teacher all run the moving average of the
    trained weights (the laptop budget's policy_average), which after a few iterations is not
    the last trained policy."""
    run = RunDir(teacher_run)
    loaded = run.load_checkpoint(run.checkpoint_path("latest"))
    average = loaded[AVERAGE_KEY]
    assert average["updates"] == loaded["iteration"] >= 2  # one per iteration
    first = average["policy"]["mlp.0.weight"]
    assert not torch.equal(first, loaded["algorithm"]["actor_state_dict"]["mlp.0.weight"])
    student = session.new_student(teacher_run, tmp_path / "student", **_small())
    assert torch.equal(student.alg.teacher.state_dict()["mlp.0.weight"], first)
    obs = student.venv.get_observations()
    policy = Policy(teacher_run, dict(obs.items()), student.env.num_actions)
    assert torch.equal(policy.model.state_dict()["mlp.0.weight"], first)
    student.env.close()
