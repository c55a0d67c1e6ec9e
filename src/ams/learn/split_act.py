"""The policy's action first, the rest of rsl-rl's ``act`` beside the physics.

rsl-rl's ``act`` computes the action, then what only the update reads: PPO's value
estimate, DAgger's teacher label. The environment needs only the action, so the rest can
run on the calling thread while the simulator's other threads step the robots
(``SimBackend.step``'s ``alongside``); on the laptop's two cores the critic's ~0.6 ms of
each ~1.3 ms call then overlaps the physics instead of leaving a core idle. Each half is
rsl-rl 5.5's own ``act`` split in two (tests/test_train.py holds them to the transition
``act`` stores)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from rsl_rl.algorithms import PPO, Distillation
from tensordict import TensorDict


def split_act(alg: object, obs: TensorDict) -> tuple[torch.Tensor, Callable[[], None]]:
    """The actions to step with and the rest of the transition, to call before
    ``process_env_step``. An algorithm not known here acts whole (the rest does nothing)."""
    if isinstance(alg, PPO):
        t = alg.transition
        t.hidden_states = (alg.actor.get_hidden_state(), alg.critic.get_hidden_state())
        t.actions = alg.actor(obs, stochastic_output=True).detach()
        t.observations = obs

        def value() -> None:  # the actor's distribution stays this step's until it acts again
            t.values = alg.critic(obs).detach()
            t.actions_log_prob = alg.actor.get_output_log_prob(t.actions).detach()  # type: ignore
            t.distribution_params = tuple(p.detach()
                                          for p in alg.actor.output_distribution_params)

        return t.actions, value
    if isinstance(alg, Distillation):
        d = alg.transition
        d.actions = alg.student(obs, stochastic_output=True).detach()
        d.observations = obs

        def label() -> None:
            d.privileged_actions = alg.teacher(obs).detach()

        return d.actions, label
    return alg.act(obs), lambda: None  # type: ignore[attr-defined]
