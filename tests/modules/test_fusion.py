import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.metrics import message_statistics
from ucmar.modules import MessageFusion, PolicyHead
from ucmar.modules.message_init import init_message_layers
from ucmar.strategies import build_strategy


@pytest.mark.parametrize("init", ["orthogonal", "default"])
@pytest.mark.parametrize("context", [True, False])
def test_fuse_with_zero_message_is_exactly_z(context, init):
    torch.manual_seed(0)
    fusion = MessageFusion(d=8, d_msg=5, context=context, init=init)
    z = torch.randn(3, 4, 8) * 10
    assert torch.equal(fusion.fuse(z, torch.zeros(3, 4, 5)), z)
    # through the module: a closed gate with an arbitrary message
    td = TensorDict(
        {
            "agents": TensorDict(
                {
                    "z_obs": z,
                    "message": torch.randn(3, 4, 5) * 100,
                    "gate_weight": torch.zeros(3, 4, 1),
                },
                [3, 4],
            )
        },
        [3],
    )
    assert torch.equal(fusion(td).get(keys.Z_FUSE), z)


def test_fuse_uses_message_and_gate_scales_it():
    torch.manual_seed(0)
    fusion = MessageFusion(d=8)
    z, m = torch.randn(2, 8), torch.randn(2, 8)
    assert not torch.allclose(fusion.fuse(z, m), z)
    half = TensorDict(
        {
            "agents": TensorDict(
                {"z_obs": z, "message": m, "gate_weight": torch.tensor([[0.0], [1.0]])}, [2]
            )
        },
        [],
    )
    out = fusion(half).get(keys.Z_FUSE)
    assert torch.equal(out[0], z[0])
    assert torch.allclose(out[1], fusion.fuse(z[1:], m[1:])[0], atol=1e-6)


def test_policy_head_logits_and_module_agree():
    head = PolicyHead(d=8, n_actions=5)
    z = torch.randn(2, 3, 8)
    td = TensorDict({"agents": TensorDict({"z_fuse": z}, [2, 3])}, [2])
    assert torch.equal(head(td).get(keys.LOGITS), head.logits(z))
    assert head.logits(z).shape == (2, 3, 5)


def test_orthogonal_init_preserves_norms_and_refuses_unknown_names():
    torch.manual_seed(0)
    layer = torch.nn.Linear(6, 6, bias=False)
    init_message_layers([layer], "orthogonal")
    assert torch.allclose(layer.weight @ layer.weight.T, torch.eye(6), atol=1e-5)
    x = torch.randn(10, 6)
    assert torch.allclose(layer(x).norm(dim=-1), x.norm(dim=-1), atol=1e-5)
    before = layer.weight.clone()
    init_message_layers([layer], "default")  # leaves the weights alone
    assert torch.equal(layer.weight, before)
    with pytest.raises(ValueError, match="'xavier'.*orthogonal.*default"):
        init_message_layers([layer], "xavier")


@pytest.mark.parametrize("seed", range(3))
def test_message_moves_the_policy_at_initialisation(seed, agent_td):
    """Issue 12: with PyTorch's default init the message path was inert (median
    |Fuse(z, Msg) - z| / |z| about 0.04, KL(pi_full || pi_obs) below 1e-6 nats on random
    views); the orthogonal init (the default) moves z by a quarter or more and the policy by
    more than five times the old KL. Thresholds: rel > 0.25 and KL > 1e-5 for the new init,
    rel < 0.1 and KL < 2e-6 for the old one (the two ranges do not overlap)."""
    measured = {}
    for init in ("orthogonal", "default"):
        torch.manual_seed(seed)
        parts = build_strategy("ucmar", message_init=init)
        with torch.no_grad():
            td = parts.trunk(agent_td(batch=(16,), n=8, seed=seed, grid=6))
        measured[init] = message_statistics(td, parts.head.logits, parts.fusion.fuse)
    new, old = measured["orthogonal"], measured["default"]
    assert new["message_rel_change"] > 0.25 and new["message_kl"] > 1e-5
    assert old["message_rel_change"] < 0.1 and old["message_kl"] < 2e-6
