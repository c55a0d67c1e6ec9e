"""Load a trained teacher or student from its run folder as a plain torch module."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from ams.learn.config import config_from_run
from ams.learn.models import build_model, model_spec, student_spec
from ams.learn.policy_average import deployable_state
from ams.learn.rundir import RunDir


class Policy:
    """obs dict → deterministic actions, with the run's own observation normaliser."""

    def __init__(self, run: Path, example_obs: dict[str, torch.Tensor], num_actions: int,
                 checkpoint: str = "latest"):
        rundir = RunDir(run)
        meta = rundir.read_config()
        self.kind = meta["kind"]
        self.config = config_from_run(meta, run)
        loaded = rundir.load_checkpoint(rundir.checkpoint_path(checkpoint))
        self.iteration = int(loaded["iteration"])
        p = self.config.ppo
        obs = TensorDict(example_obs, batch_size=[next(iter(example_obs.values())).shape[0]])
        # The deployable policy of each kind: the teacher's actor, the student.
        group, obs_set, key = (("teacher", "actor", "actor_state_dict") if self.kind == "teacher"
                               else ("student", "student", "student_state_dict"))
        self.group = group
        spec = (model_spec(p, stochastic=True) if self.kind == "teacher"
                else student_spec(self.config))
        self.model = build_model(spec, obs,
                                 {obs_set: [group]}, obs_set, num_actions)
        self.model.load_state_dict(deployable_state(loaded, key))
        self.model.to(next(iter(example_obs.values())).device)  # where the env steps
        self.model.eval()

    @torch.no_grad()
    def __call__(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        batch = TensorDict({self.group: obs[self.group]}, batch_size=[obs[self.group].shape[0]])
        return self.model(batch)
