"""Load a trained teacher or student from its run folder as a plain torch module."""

from __future__ import annotations

from pathlib import Path

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from ams.learn.config import config_from_run
from ams.learn.rundir import RunDir


class Policy:
    """obs dict → deterministic actions, with the run's own observation normaliser."""

    def __init__(self, run: Path, example_obs: dict[str, torch.Tensor], num_actions: int):
        rundir = RunDir(run)
        meta = rundir.read_config()
        self.kind = meta["kind"]
        self.config = config_from_run(meta, run)
        state = rundir.load_checkpoint()["algorithm"]
        p = self.config.ppo
        obs = TensorDict(example_obs, batch_size=[next(iter(example_obs.values())).shape[0]])
        if self.kind == "teacher":
            self.group = "teacher"
            self.model = MLPModel(obs, {"actor": ["teacher"]}, "actor", num_actions,
                                  list(p.hidden_dims), p.activation, obs_normalization=True,
                                  distribution_cfg={"class_name":
                                                    "rsl_rl.modules.GaussianDistribution"})
            self.model.load_state_dict(state["actor_state_dict"])
        else:
            self.group = "student"
            self.model = MLPModel(obs, {"student": ["student"]}, "student", num_actions,
                                  list(p.hidden_dims), p.activation, obs_normalization=True)
            self.model.load_state_dict(state["student_state_dict"])
        self.model.eval()

    @torch.no_grad()
    def __call__(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        batch = TensorDict({self.group: obs[self.group]}, batch_size=[obs[self.group].shape[0]])
        return self.model(batch)
