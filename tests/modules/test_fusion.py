import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.modules import MessageFusion, PolicyHead


@pytest.mark.parametrize("context", [True, False])
def test_fuse_with_zero_message_is_exactly_z(context):
    torch.manual_seed(0)
    fusion = MessageFusion(d=8, d_msg=5, context=context)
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
