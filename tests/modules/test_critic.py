import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.modules import ResidualQuantileCritic, quantile_mad, quantile_range


def critic_td(z_obs, z_fuse, active=None):
    lead = list(z_obs.shape[:-1])
    fields = {"z_obs": z_obs, "z_fuse": z_fuse}
    if active is not None:
        fields["active"] = active
    return TensorDict({"agents": TensorDict(fields, lead)}, lead[:-1])


def test_quantile_spread_measures_hand_cases():
    q = torch.tensor([[0.0, 1.0, 2.0, 5.0], [3.0, -1.0, 2.0, 2.0]])
    # row 0: range 5, mean 2, |deviations| 2, 1, 0, 3 -> 1.5
    # row 1 (unsorted): range 3 - (-1) = 4, mean 1.5, |dev| 1.5, 2.5, 0.5, 0.5 -> 1.25
    assert quantile_range(q).squeeze(-1).tolist() == [5.0, 4.0]
    assert quantile_mad(q).squeeze(-1).tolist() == [1.5, 1.25]


def test_outputs_shapes_and_decomposition():
    torch.manual_seed(0)
    critic = ResidualQuantileCritic(d=8, n_quantiles=6, hidden=16)
    z_obs, z_fuse = torch.randn(2, 3, 4, 8), torch.randn(2, 3, 4, 8)
    td = critic(critic_td(z_obs, z_fuse))
    q_nc, dq, q = (td.get(k) for k in (keys.QUANTILES_NC, keys.QUANTILES_DELTA, keys.QUANTILES))
    assert q.shape == q_nc.shape == dq.shape == (2, 3, 4, 6)
    assert torch.equal(q, q_nc + dq)
    assert torch.allclose(td.get(keys.STATE_VALUE), q.mean(-1, keepdim=True))
    assert td.get(keys.STATE_VALUE).shape == (2, 3, 4, 1)
    spread = td.get(keys.VALUE_UNCERTAINTY)
    assert torch.equal(spread, q.max(-1, keepdim=True).values - q.min(-1, keepdim=True).values)


def test_residual_exactly_zero_without_communication():
    critic = ResidualQuantileCritic(d=8, n_quantiles=4)
    z = torch.randn(5, 8)
    td = critic(critic_td(z, z.clone()))
    assert torch.equal(td.get(keys.QUANTILES_DELTA), torch.zeros(5, 4))
    assert torch.equal(td.get(keys.QUANTILES), td.get(keys.QUANTILES_NC))


def test_centralised_base_sees_team_mean_and_is_permutation_equivariant():
    torch.manual_seed(0)
    z = torch.randn(1, 5, 8)
    active = torch.tensor([[True, True, True, True, False]])
    for centralised in (False, True):
        critic = ResidualQuantileCritic(d=8, n_quantiles=4, centralised=centralised)
        base = critic(critic_td(z, z, active)).get(keys.QUANTILES_NC)
        other = z.clone()
        other[0, 1] += 1.0
        moved = critic(critic_td(other, other, active)).get(keys.QUANTILES_NC)
        assert torch.equal(base[0, 0], moved[0, 0]) is (not centralised)
        # the inactive agent's z never enters the team mean
        ghost = z.clone()
        ghost[0, 4] += 5.0
        assert torch.allclose(
            critic(critic_td(ghost, ghost, active)).get(keys.QUANTILES_NC)[0, :4], base[0, :4]
        )
        perm = torch.tensor([3, 0, 4, 1, 2])
        permuted = critic(critic_td(z[:, perm], z[:, perm], active[:, perm])).get(keys.QUANTILES_NC)
        assert torch.allclose(permuted, base[:, perm], atol=1e-6)


def test_detach_input_stops_gradient():
    for detach, expect_grad in ((False, True), (True, False)):
        critic = ResidualQuantileCritic(d=4, n_quantiles=3, detach_input=detach)
        z_obs = torch.randn(3, 4, requires_grad=True)
        z_fuse = torch.randn(3, 4, requires_grad=True)
        critic(critic_td(z_obs, z_fuse)).get(keys.QUANTILES).sum().backward()
        assert (z_obs.grad is not None) is expect_grad
        assert (z_fuse.grad is not None) is expect_grad
