"""No work on inactive agents (issue 13): the encoder runs on the active agents' views only.

Finished agents are padding: every loss term masks them and no messenger, selector or
critic reads them. So encoding only the active agents (``z_obs = 0`` for the others) must
leave the active agents' ``z_obs``, every loss term and every gradient as they are.
"""

import pytest
import torch
from helpers import ppo_loss
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import comm_preset
from ucmar.envs.factory import make_env_from_config
from ucmar.losses import UcmarLoss
from ucmar.modules.encoder import ObservationEncoder
from ucmar.strategies import build_policy


def _views(*lead):
    torch.manual_seed(0)
    return torch.rand(*lead, 3, 11, 11).round()


@pytest.mark.parametrize("kind", ["cnn", "mlp"])
def test_only_the_active_views_are_encoded(kind):
    encoder = ObservationEncoder(3, 11, d=8, channels=4, kind=kind)
    rows = []
    encoder.net.register_forward_hook(lambda m, args, out: rows.append(args[0].shape[0]))
    observation = _views(2, 5)
    active = torch.tensor([[True, False, True, True, False], [False] * 4 + [True]])
    td = encoder(TensorDict({keys.OBSERVATION: observation, keys.ACTIVE: active}, [2, 5]))
    z_obs = td.get(keys.Z_OBS)
    assert rows == [4]  # the 4 active agents, not the 10 slots
    assert torch.equal(z_obs[~active], torch.zeros(6, 8))
    torch.testing.assert_close(z_obs[active], encoder.encode(observation)[active])


def test_without_an_active_agent_nothing_is_encoded():
    encoder = ObservationEncoder(3, 11, d=8, channels=4)
    rows = []
    encoder.net.register_forward_hook(lambda m, args, out: rows.append(args[0].shape[0]))
    td = encoder(TensorDict({keys.OBSERVATION: _views(2, 3),
                             keys.ACTIVE: torch.zeros(2, 3, dtype=torch.bool)}, [2, 3]))
    assert rows == [] and torch.equal(td.get(keys.Z_OBS), torch.zeros(2, 3, 8))


def test_without_an_active_key_every_agent_is_encoded():
    encoder = ObservationEncoder(3, 11, d=8, channels=4)
    observation = _views(2, 3)
    td = encoder(TensorDict({keys.OBSERVATION: observation}, [2, 3]))
    torch.testing.assert_close(td.get(keys.Z_OBS), encoder.encode(observation))


@pytest.mark.parametrize("name", ["none", "ucmar", "tarmac", "ic3net"])
def test_inactive_agents_change_no_loss_term_and_no_gradient(tiny, name):
    cfg = tiny(comm=comm_preset(name))
    torch.manual_seed(0)
    env = make_env_from_config(cfg.env, num_envs=2, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side,
                          env.core.observation_channels)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        rollout = env.rollout(8, policy.collection_policy(), break_when_any_done=False)
    loss_fn = ppo_loss(policy, cfg.comm)
    loss_fn.make_value_estimator(gamma=0.9, lmbda=0.8)
    with torch.no_grad():
        loss_fn.value_estimator(rollout)
    flat = rollout.exclude("next").reshape(-1)
    flat.set(("next", *keys.REWARD), rollout.get(("next", *keys.REWARD)).flatten(0, 1))
    # half of the agent-steps finished (every env keeps one active agent): padding
    active = torch.rand(flat.get(keys.ACTIVE).shape, generator=torch.Generator().manual_seed(1))
    active = (active < 0.5) | (torch.arange(active.shape[-1]) == 0)
    flat.set(keys.ACTIVE, active)

    def terms_and_grads(in_keys):
        policy.parts.encoder.in_keys = in_keys
        policy.zero_grad(set_to_none=True)
        losses = loss_fn(flat.clone())
        UcmarLoss.total(losses).backward()
        grads = {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}
        return {k: v.detach() for k, v in losses.items() if k.startswith("loss_")}, grads

    everyone = terms_and_grads([keys.OBSERVATION])
    active_only = terms_and_grads([keys.OBSERVATION, keys.ACTIVE])
    assert everyone[0].keys() == active_only[0].keys()
    for key in everyone[0]:
        torch.testing.assert_close(active_only[0][key], everyone[0][key])
    assert everyone[1].keys() == active_only[1].keys()
    for key in everyone[1]:
        torch.testing.assert_close(active_only[1][key], everyone[1][key], rtol=1e-5, atol=1e-7)
