"""`ams train`: the PPO teacher (rsl-rl's PPO) with adaptive sampling and adaptive reward
shaping, in one run folder, resumable exactly and interruptible with a checkpoint."""

from __future__ import annotations

import contextlib
import io
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from rsl_rl.algorithms import PPO
from tensordict import TensorDict
from torch.utils.tensorboard import SummaryWriter

from ams.errors import AmsError
from ams.learn.adaptive_sampling import (
    MotionOutcomes,
    initial_probabilities,
    update_probabilities,
)
from ams.learn.config import TrainConfig, to_dict
from ams.learn.distributed import (
    ONE_PROCESS,
    Ranks,
    any_rank,
    from_environment,
    max_over_ranks,
    process_group_backend,
    rank_runtime,
    sum_over_ranks,
)
from ams.learn.models import model_spec
from ams.learn.normalization import use_two_pass_normalization
from ams.learn.policy_average import AVERAGE_KEY, PolicyAverage
from ams.learn.reward_shaping import ErrorTable, update_sigma
from ams.learn.rundir import RunDir
from ams.learn.split_act import split_act
from ams.learn.start_bins import StartBins
from ams.learn.symmetry import use_lean_mirror_loss
from ams.learn.vecenv import RslEnv
from ams.motion.clip import Clip
from ams.motion.library import Library
from ams.robot import load_robot
from ams.task.env import TrackingEnv
from ams.task.mirror import augment
from ams.task.terminations import RULES

if TYPE_CHECKING:  # the evaluator is handed in by the caller (cli, demo)
    from ams.evaluate.curve import FrameZeroResult


def load_library_clips(path: Path, splits: tuple[str, ...] = ("train",)) -> list[Clip]:
    """The split's clips, each verified first (file, sha256, then every rule of
    ``ams motion check``): a run never starts on a clip the checks would refuse."""
    library = Library.open(path)
    names = sorted(n for n, e in library.entries.items() if e.split in splits)
    if not names:
        raise AmsError(f"{path}: no clips in split(s) {', '.join(splits)}")
    clips = []
    for name in names:
        clip, problems = library.checked_clip(library.entries[name])
        if problems or clip is None:
            raise AmsError(f"{path}: clip {name!r} is invalid: {problems[0]} "
                           f"(see ams motion check {path})")
        clips.append(clip)
    return clips


def ppo_cfg(cfg: TrainConfig, ranks: Ranks = ONE_PROCESS) -> dict:
    """rsl-rl's configuration dictionary for PPO on the teacher observations."""
    p = cfg.ppo
    symmetry = None if p.symmetry == "none" else {
        "data_augmentation_func": augment, "use_data_augmentation": p.symmetry == "augment",
        "use_mirror_loss": p.symmetry == "loss", "mirror_loss_coeff": p.mirror_loss_coef}
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "obs_groups": {"actor": ["teacher"], "critic": ["teacher"]},
        "multi_gpu": ranks.rsl_rl_config(),
        "algorithm": {
            "class_name": "rsl_rl.algorithms.PPO", "learning_rate": p.learning_rate,
            "schedule": p.schedule, "desired_kl": p.desired_kl,
            "num_learning_epochs": p.num_learning_epochs, "num_mini_batches": p.num_mini_batches,
            "entropy_coef": p.entropy_coef, "gamma": p.gamma, "lam": p.lam,
            "clip_param": p.clip_param, "value_loss_coef": p.value_loss_coef,
            "max_grad_norm": p.max_grad_norm, "symmetry_cfg": symmetry,
            "use_mixed_precision": p.mixed_precision,
        },
        "actor": model_spec(p, stochastic=True),
        "critic": model_spec(p, stochastic=False),
    }


class Trainer:
    """Owns the environment, the algorithm and the adaptive state of one run."""

    policy_group = "teacher"  # the observation group its deployable policy reads

    def __init__(self, cfg: TrainConfig, clips: list[Clip], out: Path):
        self.cfg = cfg
        self.clips = clips
        self.run = RunDir(out)
        # Under torchrun each rank steps its own environments (its own seed); rank 0's
        # weights are broadcast, and only rank 0 writes the run folder (learn/distributed).
        self.ranks = from_environment(process_group_backend(cfg.runtime.device))
        torch.manual_seed(cfg.seed + self.ranks.rank)  # exploration noise differs by rank
        robot = load_robot(cfg.task.robot)
        self.env = TrackingEnv(cfg.task, robot, clips, cfg.num_envs,
                               seed=cfg.seed + self.ranks.rank,
                               runtime=rank_runtime(cfg.runtime, self.ranks))
        # Only the observation groups its algorithm reads reach rsl-rl's rollout storage.
        groups = self.algorithm_cfg()["obs_groups"].values()
        self.venv = RslEnv(self.env, groups=tuple(dict.fromkeys(g for gs in groups for g in gs)))
        with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints the models
            self.alg = self.build_algorithm()
        use_two_pass_normalization(*(m for m in vars(self.alg).values()
                                     if isinstance(m, torch.nn.Module)))
        if self.ranks.distributed:
            self.alg.broadcast_parameters()
        # The deployable policy: a moving average of the trained one's weights (or itself).
        self.average = PolicyAverage(self.alg.get_policy(), cfg.policy_average) \
            if cfg.policy_average is not None else None
        self.iteration = 0
        self.base_learning_rate = float(self.alg.learning_rate)  # what an anneal starts from
        self.trained_s = 0.0  # wall-clock seconds of training so far, across resumes
        self.outcomes = MotionOutcomes(self.env.num_motions)
        self.errors = ErrorTable({k: (v.shape[0], v.shape[1])
                                  for k, v in self.env.adaptive.sigma.items()})
        self.sigma_defaults = {t.name: float(t.sigma) for t in self.env.spec.terms
                               if t.sigma is not None}
        if cfg.adaptive_sampling:
            self.env.adaptive.sampling_probs = initial_probabilities(
                self.env.bank.lengths, cfg.adaptive_sampling).to(self.env.device)
        self.start_bins = StartBins(self.env.bank.lengths, 1.0 / self.env.step_dt,
                                    cfg.start_bins) if cfg.start_bins else None
        if self.start_bins:
            self.env.adaptive.start_bin_frames = self.start_bins.bin_frames
            self.env.adaptive.start_probs = self.start_bins.probabilities().to(self.env.device)
        self.motion_names = self.env.bank.names
        self.update_threads = os.cpu_count() or 1
        self.best_score: tuple[float, float] | None = None  # of the best frame-0 evaluation
        # Each motion's outcome at the last adaptive-sampling judgement (refail_share);
        # before the first every motion counts as failed, so none is a relapse.
        self.failed_before = torch.ones(self.env.num_motions, dtype=torch.bool)
        self.sampling_from_evaluation = False  # set by train(), which knows its evaluator

    def algorithm_cfg(self) -> dict:
        """rsl-rl's configuration of the run's algorithm."""
        return ppo_cfg(self.cfg, self.ranks)

    def build_algorithm(self):
        algorithm = PPO.construct_algorithm(self.venv.get_observations(), self.venv,
                                            self.algorithm_cfg(), str(self.env.device))
        use_lean_mirror_loss(algorithm)
        return algorithm

    # -- state ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "algorithm": self.alg.save(), "learning_rate": self.alg.learning_rate,
            "iteration": self.iteration, "trained_s": self.trained_s,
            "sampling_probs": self.env.adaptive.sampling_probs.cpu().clone(),
            "sigma": {k: v.cpu().clone() for k, v in self.env.adaptive.sigma.items()},
            "outcomes": self.outcomes.state_dict(), "errors": self.errors.state_dict(),
            "motion_names": self.motion_names, "env_generator": self.env.generator.get_state(),
            "torch_rng": torch.get_rng_state(), "config": to_dict(self.cfg),
            # The policy's exploration noise is drawn on the env's device.
            "device_rng": torch.cuda.get_rng_state(self.env.device)
            if self.env.device.type == "cuda" else None,
            "start_bins": self.start_bins.state_dict() if self.start_bins else None,
            "best_score": list(self.best_score) if self.best_score else None,
            "failed_before": self.failed_before.clone(),
            AVERAGE_KEY: self.average.state_dict() if self.average else None,
            # The robots mid-episode and the observations the next rollout starts from.
            "env": self.env.state_dict(), "observations": dict(self.venv._obs),
            "observation_noise": self.venv.noise_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state["motion_names"] != self.motion_names:
            raise AmsError("the library's clips differ from the run's; resume with the same "
                           "--motions")
        self.alg.load(state["algorithm"], None, strict=True)
        self.alg.learning_rate = state["learning_rate"]
        for group in self.alg.optimizer.param_groups:
            group["lr"] = state["learning_rate"]
        self.iteration = state["iteration"]
        self.trained_s = float(state.get("trained_s", 0.0))
        device = self.env.device
        self.env.adaptive.sampling_probs = state["sampling_probs"].to(device).clone()
        for key, value in state["sigma"].items():
            self.env.adaptive.sigma[key] = value.to(device).clone()
        self.outcomes.load_state_dict(state["outcomes"])
        self.errors.load_state_dict(state["errors"])
        if self.ranks.is_main:  # the checkpoint holds rank 0's robots and random streams
            self.env.generator.set_state(state["env_generator"])
            torch.set_rng_state(state["torch_rng"])
            if state.get("device_rng") is not None and device.type == "cuda":
                torch.cuda.set_rng_state(state["device_rng"], device)
        if self.average and state.get(AVERAGE_KEY):
            self.average.load_state_dict(state[AVERAGE_KEY])
        if "failed_before" in state:
            self.failed_before = state["failed_before"].clone()
        best = state.get("best_score")
        self.best_score = (float(best[0]), float(best[1])) if best else None
        if self.start_bins and state.get("start_bins"):
            self.start_bins.load_state_dict(state["start_bins"])
        if "env" in state and self.ranks.is_main:
            self.env.load_state_dict(state["env"])
            self.venv._obs = {k: v.to(self.env.device).clone()
                              for k, v in state["observations"].items()}
            self.venv.load_noise_state(state.get("observation_noise"))

    def eval_policy(self) -> Callable[[dict[str, torch.Tensor]], torch.Tensor]:
        """The deployable policy (the averaged one where the run keeps an average),
        deterministic (its mean action), for evaluation rollouts."""
        model = self.average.policy if self.average else self.alg.get_policy()
        group = self.policy_group
        device = self.env.device  # the networks'; evaluation's own env may be elsewhere

        @torch.no_grad()
        def act(obs: dict[str, torch.Tensor]) -> torch.Tensor:
            x = obs[group]
            return model(TensorDict({group: x.to(device)}, batch_size=[x.shape[0]])).to(x.device)

        return act

    def save(self) -> Path | None:
        if not self.ranks.is_main:
            return None
        return self.run.save_checkpoint(self.state_dict(), self.iteration)

    def _keep_if_best(self, logs: dict[str, float]) -> None:
        """Keep the policy whose frame-0 evaluation is the best so far (success first,
        then frames tracked): on a few clips the curve moves by tens of points between
        evaluations, and the last iteration is rarely the best policy the run found."""
        score = (logs["Eval/success_pct"], logs["Eval/frames_tracked_pct"])
        if self.best_score is not None and score <= self.best_score:
            return
        self.best_score = score
        if self.ranks.is_main:
            self.run.save_best(self.state_dict(), {
                "iteration": self.iteration, "success_pct": score[0],
                "frames_tracked_pct": score[1]})

    # -- adaptive learning ---------------------------------------------------------------
    def _adapt(self) -> dict[str, float]:
        logs: dict[str, float] = {}
        it = self.iteration
        sampling, shaping = self.cfg.adaptive_sampling, self.cfg.reward_shaping
        if sampling and not self.sampling_from_evaluation and it % sampling.interval == 0:
            outcomes = self.outcomes  # pooled over the ranks: one global judgement
            sum_over_ranks(outcomes.episodes, outcomes.failures, outcomes.error_sum)
            max_over_ranks(outcomes.error_max)
            seen, failed, e_mean, e_max = outcomes.summary(sampling.fail_rate)
            self._resample(failed, e_mean, e_max, seen)
            self.outcomes = MotionOutcomes(self.env.num_motions)
        if shaping and it % shaping.interval == 0:
            sum_over_ranks(*self.errors.sums.values(), self.errors.counts)
            update_sigma(self.env.adaptive.sigma, self.sigma_defaults, self.errors, shaping)
            self.errors.clear()
        p = self.env.adaptive.sampling_probs
        logs["Adaptive/sampling_entropy"] = float(-(p * p.clamp(min=1e-12).log()).sum()
                                                  / math.log(max(len(p), 2)))
        logs["Adaptive/sampling_max_prob"] = float(p.max())
        if self.start_bins:
            logs["Adaptive/start_bins_entropy"] = self.start_bins.entropy()
        for name, table in self.env.adaptive.sigma.items():
            logs[f"Sigma/{name}_mean"] = float(table.mean())
            logs[f"Sigma/{name}_min"] = float(table.min())
        return logs

    def _resample(self, failed: torch.Tensor, e_mean: torch.Tensor, e_max: torch.Tensor,
                  seen: torch.Tensor) -> None:
        """The paper's probability update from one judgement of the motions."""
        sampling = self.cfg.adaptive_sampling
        if sampling is None or not seen.any():
            return
        # On the host: a few numbers per motion, once per evaluation.
        self.env.adaptive.sampling_probs = update_probabilities(
            self.env.adaptive.sampling_probs.cpu(), failed, e_mean, e_max, seen, sampling,
            source=self.env.bank.is_synthetic.cpu(), failed_before=self.failed_before
        ).to(self.env.device)
        self.failed_before = torch.where(seen, failed, self.failed_before)
        if self.ranks.is_main:
            self.run.append_line("sampling_history.jsonl", {
                "iteration": self.iteration, "motions": self.motion_names,
                "probs": self.env.adaptive.sampling_probs.tolist()})

    def _resample_from(self, result: FrameZeroResult) -> None:
        """Adaptive sampling from a frame-0 evaluation, matched to the bank by name."""
        index = [result.names.index(name) for name in self.motion_names]
        self._resample(result.failed[index], result.mean_error_m[index],
                       result.max_error_m[index], torch.ones(len(index), dtype=torch.bool))

    def _update(self) -> dict:
        """The PPO update on every core: the physics threads are idle meanwhile, and the
        rollout keeps torch to one thread so that it never contends with them."""
        threads = torch.get_num_threads()
        torch.set_num_threads(self.update_threads)
        try:
            return self.alg.update()
        finally:
            torch.set_num_threads(threads)

    def progress(self) -> float:
        """How much of the run's budget is spent, 0 to 1: iterations of max_iterations or
        minutes of the time limit, whichever is further on."""
        cfg = self.cfg
        done = self.iteration / cfg.max_iterations if cfg.max_iterations else 1.0
        if cfg.time_limit_min:
            done = max(done, self.trained_s / (60.0 * cfg.time_limit_min))
        return min(done, 1.0)

    @property
    def final_lr_factor(self) -> float | None:
        return self.cfg.ppo.final_lr_factor

    def _anneal_learning_rate(self) -> None:
        """Linear decay to ``final_lr_factor`` of the rate over the budget: smaller steps
        as the run ends, so the policy it finishes with keeps the clips it has learned."""
        factor = self.final_lr_factor
        if factor is None:
            return
        progress = torch.tensor([self.progress()], dtype=torch.float64)
        max_over_ranks(progress)  # one rate on every rank, whose clocks differ a little
        rate = self.base_learning_rate * (1.0 - (1.0 - factor) * float(progress))
        self.alg.learning_rate = rate
        for group in self.alg.optimizer.param_groups:
            group["lr"] = rate

    # -- the loop ------------------------------------------------------------------------
    def iterate(self) -> dict[str, float]:
        """One PPO iteration: rollout, update, adaptive learning; returns its scalars."""
        start = time.perf_counter()
        curriculum = self.cfg.termination_curriculum
        if curriculum:
            self.env.adaptive.termination_scale.fill_(curriculum.scale(self.iteration))
        if self.cfg.assist_curriculum:
            self.env.adaptive.assist_scale.fill_(self.cfg.assist_curriculum.scale(self.iteration))
        obs = self.venv.get_observations()
        steps = self.cfg.ppo.num_steps_per_env
        motions, errors, term_means = [], [], []
        self.alg.train_mode()
        self.env.physics_s = 0.0
        policy_s = 0.0  # the policy's share of the rollout: acting, storage, returns
        beside_s = 0.0  # the policy's work run beside the physics (inside physics_s)

        def timed(rest: Callable[[], None]) -> Callable[[], None]:
            def run() -> None:
                nonlocal beside_s
                tick = time.perf_counter()
                rest()
                beside_s += time.perf_counter() - tick
            return run

        with torch.no_grad():
            for _ in range(steps):
                tick = time.perf_counter()
                actions, rest = split_act(self.alg, obs)
                policy_s += time.perf_counter() - tick
                motions.append(self.env.motion)  # replaced, not changed in place, by a step
                obs, rewards, dones, extras = self.venv.step(actions, timed(rest))
                tick = time.perf_counter()
                self.alg.process_env_step(obs, rewards, dones, extras)
                policy_s += time.perf_counter() - tick
                errors.append(self.env.info.errors_packed)
                term_means.append(self.env.info.term_means)
            tick = time.perf_counter()
            self.alg.compute_returns(obs)
            policy_s += time.perf_counter() - tick
        # Once per rollout, not per step: at laptop sizes each small op costs ~10-50 µs.
        # errors_packed holds info.errors side by side in that dict's order: split it by
        # the same dict's widths, so each table is found by its term's name.
        layout = {name: table.shape[1] for name, table in self.env.info.errors.items()}
        self.errors.add(torch.cat(motions).cpu(), dict(zip(
            layout, torch.cat(errors).cpu().split(list(layout.values()), dim=1), strict=True)))
        term_sums = dict(zip(self.env.info.terms,
                             torch.stack(term_means).sum(0).tolist(), strict=True))
        collect = time.perf_counter() - start
        tick = time.perf_counter()
        self._anneal_learning_rate()
        losses = self._update()
        if self.average:
            self.average.update(self.alg.get_policy())
        update_s = time.perf_counter() - tick
        finished = self.env.take_finished()
        for rec in finished:
            self.outcomes.add(rec.motion, rec.failed, rec.mean_error, rec.max_error)
        if self.start_bins:
            failed = [r for r in finished if r.failed]
            self.start_bins.record(torch.tensor([r.motion for r in failed], dtype=torch.long),
                                   torch.tensor([r.end_frame for r in failed], dtype=torch.long))
            sum_over_ranks(self.start_bins.pending)
            self.start_bins.update()
            self.env.adaptive.start_probs = self.start_bins.probabilities().to(self.env.device)
        self.iteration += 1
        logs = {f"Loss/{k}": float(v) for k, v in losses.items()}
        logs.update({f"Reward/{k}": v / steps for k, v in term_sums.items()})
        logs["Reward/total"] = sum(term_sums.values()) / steps
        if finished:
            logs["Episode/success"] = sum(not r.failed for r in finished) / len(finished)
            logs["Episode/mean_error_m"] = sum(r.mean_error for r in finished) / len(finished)
            logs["Episode/max_error_m"] = max(r.max_error for r in finished)
            for rule in RULES:  # the share of finished episodes each rule ended
                logs[f"Episode/{rule}"] = sum(rule in r.ended_by for r in finished) / \
                    len(finished)
            logs["Episode/length_s"] = sum(r.frames for r in finished) / len(finished) * \
                self.env.step_dt
        logs["Perf/collect_s"] = collect
        logs["Perf/physics_s"] = self.env.physics_s
        logs["Perf/policy_s"] = policy_s
        logs["Perf/task_s"] = collect - self.env.physics_s - policy_s
        logs["Perf/update_s"] = update_s
        logs["Perf/policy_beside_physics_s"] = beside_s
        logs["Policy/learning_rate"] = float(self.alg.learning_rate)
        logs["Curriculum/termination_scale"] = float(self.env.adaptive.termination_scale)
        if self.cfg.task.assist:
            logs["Curriculum/assist_scale"] = float(self.env.adaptive.assist_scale)
        if self.alg.get_policy().distribution is not None:
            logs["Policy/action_std"] = float(self.alg.get_policy().output_std.detach().mean())
        logs.update(self._adapt())
        logs["Perf/iteration_s"] = time.perf_counter() - start
        logs["Perf/steps_per_s"] = steps * self.env.num_envs / logs["Perf/iteration_s"]
        return logs

    def train(self, progress=None,
              evaluate: Callable[[Callable], FrameZeroResult] | None = None) -> str:
        """Run until max_iterations or the time limit; Ctrl-C saves and stops cleanly.
        ``evaluate`` (ams.evaluate.curve) scores the deterministic policy from frame 0 of
        every clip each ``eval_interval`` iterations. Returns why it stopped."""
        cfg = self.cfg
        # The paper judges motions by evaluation; without one, by the training episodes.
        self.sampling_from_evaluation = bool(
            cfg.adaptive_sampling and cfg.adaptive_sampling.source == "evaluation"
            and evaluate and cfg.eval_interval)
        main = self.ranks.is_main
        writer = SummaryWriter(str(self.run.tensorboard), purge_step=self.iteration) \
            if main else None
        # The time limit counts the minutes a resumed run already trained, as max_iterations
        # counts its iterations: trained_s is the run's total, kept current by clock().
        start, trained_before = time.monotonic(), self.trained_s

        def clock() -> float:
            self.trained_s = trained_before + time.monotonic() - start
            return self.trained_s

        limit_s = cfg.time_limit_min * 60 if cfg.time_limit_min else None
        reason = "max_iterations"
        last_save = time.monotonic()
        iteration_s = eval_s = 0.0  # the last ones' durations, to foresee the last iteration
        try:
            while self.iteration < cfg.max_iterations:
                trained = clock()
                if any_rank(bool(limit_s and trained > limit_s)):
                    reason = "time_limit"  # every rank stops at the same iteration
                    break
                # The run's final policy, the most trained, is evaluated too: after the
                # last of max_iterations, or after the one the time limit will end on.
                ends_in_time = any_rank(bool(limit_s and trained + iteration_s + eval_s
                                             > limit_s))
                last = self.iteration + 1 >= cfg.max_iterations or ends_in_time
                logs = self.iterate()
                iteration_s = logs["Perf/iteration_s"]
                evaluated = bool(evaluate and cfg.eval_interval and (
                    self.iteration % cfg.eval_interval == 0 or last))
                if evaluate and evaluated:
                    began = time.monotonic()
                    result = evaluate(self.eval_policy())
                    eval_s = time.monotonic() - began
                    logs.update(result.logs)
                    logs["Perf/eval_s"] = eval_s  # outside Perf/iteration_s
                    self._keep_if_best(logs)
                    if self.sampling_from_evaluation:
                        self._resample_from(result)
                if writer is not None:
                    for key, value in logs.items():
                        writer.add_scalar(key, value, self.iteration)
                    self.run.append_metrics({"iteration": self.iteration, **logs})
                if progress:
                    progress(self.iteration, logs)
                clock()  # the checkpoint holds this iteration's time too
                if self.iteration % cfg.save_interval == 0 or (
                        time.monotonic() - last_save > 60 * cfg.save_interval_min):
                    self.save()
                    last_save = time.monotonic()
                if ends_in_time and evaluated:
                    # Its final policy is scored and another iteration with its evaluation
                    # would not fit: stop here, not one unscored iteration later.
                    reason = "time_limit"
                    break
        except KeyboardInterrupt:
            reason = "interrupted"
        finally:
            clock()
            self.save()
            self.env.close()
            if writer is not None:
                adaptive = self.env.adaptive
                self.run.write_adaptive(self.motion_names, adaptive.sampling_probs,
                                        adaptive.sigma)
                writer.close()
                from ams.learn.curves import (
                    evaluation_per_clip,
                    sampling_evolution,
                    training_curves,
                )

                training_curves(self.run.root)
                evaluation_per_clip(self.run.root)
                sampling_evolution(self.run.root)
        return reason
