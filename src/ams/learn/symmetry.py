"""The mirror-symmetry loss at about half of rsl-rl's cost, with the same value and gradient.

rsl-rl's ``Symmetry.compute_loss`` runs the actor, with a graph, on each minibatch and its
mirror image stacked, then compares the mirrored half's actions with the mirror of the
original half's, detached. Only the mirrored half carries a gradient, so here the target
comes from a forward pass without a graph and only the mirrored observations (of the groups
the actor reads) go through the actor with one (README, `ams bench train`: the update's
cost of the loss).
"""

from __future__ import annotations

import torch
from rsl_rl.extensions import Symmetry
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from ams.task.mirror import TaskMirror


class MirrorLoss(Symmetry):
    """rsl-rl's mirror loss (``use_mirror_loss``) computed without its wasted half."""

    def compute_loss(self, actor: MLPModel, batch, original_batch_size: int) -> torch.Tensor:
        mirror: TaskMirror = self.env.mirror
        obs = batch.observations[:original_batch_size]
        mirrored = TensorDict({g: mirror.observation(g, obs[g]) for g in actor.obs_groups},
                              batch_size=[original_batch_size], device=obs.device)
        with torch.no_grad():
            target = mirror.actions(actor(obs))
        loss = torch.nn.functional.mse_loss(actor(mirrored), target)
        return loss if self.use_mirror_loss else loss.detach()


def use_lean_mirror_loss(algorithm) -> None:
    """Swap a PPO's rsl-rl mirror loss for MirrorLoss (same settings); data augmentation,
    where asked for, stays rsl-rl's own."""
    current = algorithm.symmetry
    if current is None or not current.use_mirror_loss or current.use_data_augmentation:
        return
    algorithm.symmetry = MirrorLoss(current.env, current.data_augmentation_func,
                                    use_mirror_loss=True,
                                    mirror_loss_coeff=current.mirror_loss_coeff)
