"""The one home of the policy and value networks: rsl-rl's MLPModel, as the algorithms
build it from a spec and as evaluation rebuilds it from a checkpoint."""

from __future__ import annotations

from rsl_rl.models import MLPModel
from tensordict import TensorDict

from ams.learn.config import PpoConfig, TrainConfig

MODEL_CLASS = "rsl_rl.models.MLPModel"


def model_spec(ppo: PpoConfig, stochastic: bool,
               hidden_dims: tuple[int, ...] | None = None) -> dict:
    """rsl-rl's model configuration: an ELU MLP (``ppo.hidden_dims`` unless given) with
    observation normalisation, and a Gaussian action distribution for a policy that
    explores."""
    spec = {"class_name": MODEL_CLASS, "hidden_dims": list(hidden_dims or ppo.hidden_dims),
            "activation": ppo.activation, "obs_normalization": True}
    if stochastic:
        spec["distribution_cfg"] = {"class_name": "rsl_rl.modules.GaussianDistribution",
                                    "init_std": ppo.init_std}
    return spec


def student_spec(cfg: TrainConfig) -> dict:
    """The DAgger student: deterministic, of its own size (``student_hidden_dims``)."""
    return model_spec(cfg.ppo, stochastic=False, hidden_dims=cfg.student_hidden_dims)


def build_model(spec: dict, obs: TensorDict, groups: dict[str, list[str]], obs_set: str,
                outputs: int) -> MLPModel:
    """The model of ``spec`` reading ``groups[obs_set]`` of ``obs``."""
    kwargs = {k: v for k, v in spec.items() if k != "class_name"}
    return MLPModel(obs, groups, obs_set, outputs, **kwargs)
