"""`ams distill`: DAgger. The student's actions drive the environment, the frozen teacher
labels every visited state from its privileged observations, loss ‖a_s − a_t‖² (rsl-rl's
Distillation); the student sees only the deployable observation with its history."""

from __future__ import annotations

from pathlib import Path

from rsl_rl.algorithms import Distillation

from ams.learn.config import TrainConfig
from ams.learn.distributed import ONE_PROCESS, Ranks
from ams.learn.models import student_spec
from ams.learn.policy_average import deployable_state
from ams.learn.train import Trainer, ppo_cfg
from ams.motion.clip import Clip


def distill_cfg(cfg: TrainConfig, teacher_cfg: TrainConfig, ranks: Ranks = ONE_PROCESS) -> dict:
    teacher = ppo_cfg(teacher_cfg)["actor"]
    return {
        "num_steps_per_env": cfg.ppo.num_steps_per_env,
        "obs_groups": {"student": ["student"], "teacher": ["teacher"]},
        "multi_gpu": ranks.rsl_rl_config(),
        "algorithm": {"class_name": "rsl_rl.algorithms.Distillation",
                      "learning_rate": cfg.distill_learning_rate,
                      "num_learning_epochs": cfg.distill_epochs,
                      "gradient_length": (cfg.ppo.num_steps_per_env
                                          if cfg.distill_gradient_length is None
                                          else cfg.distill_gradient_length),
                      "max_grad_norm": 1.0,
                      "loss_type": "mse", "use_mixed_precision": cfg.ppo.mixed_precision},
        "student": student_spec(cfg),
        "teacher": teacher,
    }


class Distiller(Trainer):
    """A Trainer whose algorithm is DAgger on a frozen teacher."""

    policy_group = "student"

    def __init__(self, cfg: TrainConfig, teacher_cfg: TrainConfig, teacher_state: dict,
                 clips: list[Clip], out: Path):
        self.teacher_cfg = teacher_cfg
        self.teacher_state = teacher_state
        super().__init__(cfg, clips, out)
        # The teacher's deployable policy (its weight average where it kept one) labels.
        self.alg.load({"actor_state_dict": deployable_state(teacher_state, "actor_state_dict")},
                      {"teacher": True}, strict=True)
        # The teacher's sampling probabilities carry over (DAgger has no rewards, so no σ).
        if teacher_state["motion_names"] == self.motion_names:
            self.env.adaptive.sampling_probs = teacher_state["sampling_probs"].to(
                self.env.device).clone()

    def algorithm_cfg(self) -> dict:
        return distill_cfg(self.cfg, self.teacher_cfg, self.ranks)

    def build_algorithm(self):
        return Distillation.construct_algorithm(self.venv.get_observations(), self.venv,
                                                self.algorithm_cfg(), str(self.env.device))

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["teacher_config"] = self.teacher_state["config"]
        return state

    @property
    def final_lr_factor(self) -> float | None:
        """DAgger's own schedule (distill_final_lr_factor): ppo.final_lr_factor schedules
        PPO's rate (measured on the teacher), not this regression's."""
        return self.cfg.distill_final_lr_factor
