"""The two-pass observation normaliser keeps rsl-rl's running statistics."""

import pytest
import torch
from rsl_rl.modules.normalization import EmpiricalNormalization

from ams.learn.normalization import TwoPassNormalization, use_two_pass_normalization


def _batches(seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    # Observations far from zero mean and unit scale, as joint positions and heights are.
    return [torch.randn(256, 7, generator=g) * torch.tensor([1, 3, 0.1, 10, 1, 1, 2])
            + torch.tensor([5.0, -2, 0.8, 0, 40, 1, -7]) * (k + 1) for k in range(4)]


@pytest.mark.parametrize("until", [None, 600])
def test_running_mean_and_variance_match_rsl_rls(until):
    ours, theirs = TwoPassNormalization(7, until=until), EmpiricalNormalization(7, until=until)
    for batch in _batches():
        ours.update(batch)
        theirs.update(batch)
        assert int(ours.count) == int(theirs.count)
        torch.testing.assert_close(ours.mean, theirs.mean, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(ours.std, theirs.std, rtol=1e-5, atol=1e-6)
    x = _batches(1)[0]
    torch.testing.assert_close(ours(x), theirs(x), rtol=1e-5, atol=1e-5)
    assert (int(ours.count) == 768) == (until == 600)  # stopped after passing `until`


def test_a_model_switched_over_keeps_its_statistics_and_state_dict():
    model = torch.nn.Sequential(EmpiricalNormalization(7), torch.nn.Linear(7, 2))
    model[0].update(_batches()[0])
    state = {k: v.clone() for k, v in model.state_dict().items()}
    use_two_pass_normalization(model)
    assert type(model[0]) is TwoPassNormalization
    assert model.state_dict().keys() == state.keys()
    for key, value in state.items():
        torch.testing.assert_close(model.state_dict()[key], value)
    model.eval()
    model[0].update(_batches()[1])  # evaluation mode learns nothing
    torch.testing.assert_close(model[0].mean, state["0._mean"][0])
