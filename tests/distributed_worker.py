"""One rank of tests/test_distributed.py's torchrun run: trains a tiny teacher and saves
what the test compares (weights, probabilities, σ tables, the statistics before pooling)."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from ams.learn.config import train_config
from ams.learn.train import Trainer
from ams.robot import load_robot
from ams.task.motions import standing_reference

UPDATE = 2  # the iteration whose adaptive update the test recomputes


class RecordingTrainer(Trainer):
    """Keeps this rank's own statistics just before the update that pools them."""

    def _adapt(self) -> dict[str, float]:
        if self.iteration == UPDATE:
            self.before = {
                "outcomes": {k: v.clone() for k, v in vars(self.outcomes).items()},
                "error_sums": {k: v.clone() for k, v in self.errors.sums.items()},
                "error_counts": self.errors.counts.clone(),
                "probs": self.env.adaptive.sampling_probs.clone(),
                "sigma": {k: v.clone() for k, v in self.env.adaptive.sigma.items()}}
        return super()._adapt()


def main(out: Path) -> None:
    robot = load_robot("g1_23dof")
    clips = [standing_reference(robot, 0.6), standing_reference(robot, 1.2)]
    clips[1].name = "longer"
    cfg = train_config("ams", "laptop", compile=False, num_envs=4, max_iterations=UPDATE,
                       seed=3, eval_interval=0)
    cfg.adaptive_sampling.source = "episodes"
    cfg.adaptive_sampling.interval = UPDATE
    cfg.reward_shaping.interval = UPDATE
    trainer = RecordingTrainer(cfg, clips, out / "run")
    assert trainer.train() == "max_iterations"
    torch.save({"before": trainer.before,
                "probs": trainer.env.adaptive.sampling_probs,
                "sigma": trainer.env.adaptive.sigma,
                "weights": trainer.alg.get_policy().state_dict()},
               out / f"rank{trainer.ranks.rank}.pt")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
