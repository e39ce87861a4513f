"""Value normalisation (model.value_norm): the running return statistics, the critic that
predicts standardised returns, and the loss that compares them."""

import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.config import AlgoConfig
from ucmar.losses import quantile_huber_elementwise
from ucmar.modules import ResidualQuantileCritic
from ucmar.modules.return_norm import ReturnNormalizer


def test_statistics_are_the_debiased_exponential_averages():
    norm = ReturnNormalizer(beta=0.5)
    # before any update: the identity
    assert norm.mean.item() == 0.0 and norm.std.item() == 1.0
    x = torch.tensor([1.0, -2.0])
    assert torch.equal(norm.normalise(x), x) and torch.equal(norm.denormalise(x), x)
    # first batch (1, 3): mean 2, second moment 5, the batch's own statistics
    norm.update(torch.tensor([1.0, 3.0]))
    assert norm.mean.item() == pytest.approx(2.0)
    assert norm.std.item() == pytest.approx(1.0)  # 5 - 4
    # second batch (5): weights 1/3 and 2/3 -> mean 2/3 + 10/3 = 4,
    # second moment 5/3 + 50/3 = 55/3, variance 55/3 - 16 = 7/3
    norm.update(torch.tensor([5.0]))
    assert norm.mean.item() == pytest.approx(4.0)
    assert norm.std.item() == pytest.approx((7 / 3) ** 0.5)
    assert norm.normalise(torch.tensor(4.0 + 2 * (7 / 3) ** 0.5)).item() == pytest.approx(2.0)
    # constant returns: the variance floor, not a division by 0
    flat = ReturnNormalizer(var_floor=1e-2)
    flat.update(torch.full((8,), 3.0))
    assert flat.mean.item() == pytest.approx(3.0) and flat.std.item() == pytest.approx(0.1)
    with pytest.raises(ValueError, match="beta"):
        ReturnNormalizer(beta=1.0)


def critic_td(z_obs, z_fuse):
    return TensorDict({"agents": TensorDict({"z_obs": z_obs, "z_fuse": z_fuse},
                                            list(z_obs.shape[:-1]))}, list(z_obs.shape[:-2]))


def test_the_critic_maps_its_heads_back_to_return_units():
    torch.manual_seed(0)
    plain = ResidualQuantileCritic(d=8, n_quantiles=4, hidden=16)
    normed = ResidualQuantileCritic(d=8, n_quantiles=4, hidden=16, value_norm=True)
    missing, unexpected = normed.load_state_dict(plain.state_dict(), strict=False)
    # the same heads; only the statistics are extra (buffers, saved with the critic)
    assert unexpected == [] and all(k.startswith("return_norm.") for k in missing)
    normed.return_norm.update(torch.tensor([2.0, 6.0]))  # mean 4, std 2
    z_obs, z_fuse = torch.randn(3, 5, 8), torch.randn(3, 5, 8)
    raw = plain(critic_td(z_obs, z_fuse))
    out = normed(critic_td(z_obs, z_fuse))
    assert torch.allclose(out.get(keys.QUANTILES_NC), 4 + 2 * raw.get(keys.QUANTILES_NC))
    assert torch.allclose(out.get(keys.QUANTILES_DELTA), 2 * raw.get(keys.QUANTILES_DELTA))
    assert torch.allclose(out.get(keys.STATE_VALUE), 4 + 2 * raw.get(keys.STATE_VALUE))
    assert torch.allclose(out.get(keys.VALUE_UNCERTAINTY), 2 * raw.get(keys.VALUE_UNCERTAINTY))
    # what the loss compares is the heads' own output again
    assert torch.allclose(normed.normalise_returns(out.get(keys.QUANTILES)),
                          raw.get(keys.QUANTILES), atol=1e-6)
    # no message, no residual: still exactly 0
    closed = normed(critic_td(z_obs, z_obs.clone()))
    assert closed.get(keys.QUANTILES_DELTA).abs().max().item() == 0.0
    # only the active agents' targets count: (2, 6) of ((2, 6), (100, -100))
    masked = ResidualQuantileCritic(d=8, n_quantiles=4, hidden=16, value_norm=True)
    masked.observe_returns(torch.tensor([[[2.0], [100.0]], [[6.0], [-100.0]]]),
                           torch.tensor([[True, False], [True, False]]))
    assert masked.return_norm.mean.item() == pytest.approx(4.0)
    assert masked.return_norm.std.item() == pytest.approx(2.0)
    plain.observe_returns(torch.tensor([9.0]))  # without value_norm: a no-op
    assert plain.return_norm is None


def test_a_normalised_critic_learns_the_mean_of_large_returns():
    # returns G = 100 w.p. 0.25 and 20 w.p. 0.75, E[G] = 40 by hand: with value
    # normalisation the default kappa (0.05 return-std units) fits the mean as it does for
    # returns of order 1; the fitted quantiles' mean is the midpoint-rule 40 (4 of the 16
    # midpoints lie above tau = 0.75: 4/16 * 100 + 12/16 * 20 = 40)
    torch.manual_seed(0)
    returns = torch.tensor([100.0] * 25 + [20.0] * 75)
    critic = ResidualQuantileCritic(d=4, n_quantiles=16, hidden=16, value_norm=True)
    critic.observe_returns(returns)
    z = torch.ones(100, 1, 4)
    optimiser = torch.optim.Adam(critic.parameters(), lr=1e-2)
    for _ in range(600):
        q = critic(critic_td(z, z.clone())).get(keys.QUANTILES)
        loss = quantile_huber_elementwise(critic.normalise_returns(q),
                                          critic.normalise_returns(returns.view(100, 1, 1)),
                                          kappa=AlgoConfig().kappa).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    value = critic(critic_td(z[:1], z[:1].clone())).get(keys.STATE_VALUE).item()
    assert value == pytest.approx(40.0, rel=0.02)
