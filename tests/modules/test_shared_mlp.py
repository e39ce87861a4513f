import pytest
import torch
from torch import nn

from ucmar.modules import ObservationEncoder, PolicyHead, ResidualQuantileCritic
from ucmar.modules.shared_mlp import SharedAgentMLP


def test_shared_mlp_is_the_sequential_it_replaced():
    torch.manual_seed(0)
    reference = nn.Sequential(nn.Linear(6, 4), nn.ELU(), nn.Linear(4, 3))
    torch.manual_seed(0)
    shared = SharedAgentMLP(6, 3, depth=1, num_cells=4)
    assert sum(p.numel() for p in shared.parameters()) == 6 * 4 + 4 + 4 * 3 + 3
    x = torch.randn(2, 5, 6)
    torch.testing.assert_close(shared(x), reference(x), rtol=0, atol=0)


def test_an_agents_output_depends_on_its_own_input_only():
    mlp = SharedAgentMLP(4, 2, depth=2, num_cells=8)
    x = torch.randn(3, 6, 4)
    changed = x.clone()
    changed[:, 1:] += 1.0
    torch.testing.assert_close(mlp(changed)[:, 0], mlp(x)[:, 0], rtol=0, atol=0)


def _build(part):
    if part == "encoder":
        return ObservationEncoder(3, 5, 8, kind="mlp")
    if part == "head":
        return PolicyHead(8, 5, hidden=8)
    return ResidualQuantileCritic(8, n_quantiles=4, hidden=8)


def _apply(module, part, x):
    if part == "encoder":
        return module.encode(x)
    return module.logits(x) if part == "head" else module.base_quantiles(x)


@pytest.mark.parametrize("part", ["encoder", "head", "critic"])
def test_a_state_dict_trained_at_8_agents_gives_the_same_outputs_at_32(part):
    torch.manual_seed(0)
    small = _build(part)
    with torch.no_grad():  # "trained": parameters away from their initial values
        for p in small.parameters():
            p.add_(torch.randn_like(p))
    torch.manual_seed(1)
    large = _build(part)  # another initialisation, then the small team's parameters
    large.load_state_dict(small.state_dict())
    feature = (3, 5, 5) if part == "encoder" else (8,)
    x8 = torch.rand(2, 8, *feature)
    x32 = torch.cat([x8, torch.rand(2, 24, *feature)], 1)  # 24 more agents
    out8, out32 = _apply(small, part, x8), _apply(large, part, x32)
    assert out32.shape[:2] == (2, 32)
    torch.testing.assert_close(out32[:, :8], out8, rtol=0, atol=0)
