"""Issue 12, gate consistency: with the straight-through gate (the default) UcmarLoss
evaluates the very policy that acted; the old soft gate (``gate_mode="soft"``) did not.

A ucmar policy collects a rollout on a small POGEMA map under ``ExplorationType.RANDOM``
(what the collector does); the loss then recomputes that rollout with unchanged parameters
inside its forward (which TorchRL runs under ``DETERMINISTIC``). Everything the loss's
actor pass filled is captured by wrapping ``_log_weight``.
"""

from dataclasses import replace

import pytest
import torch
from helpers import ppo_loss
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import CommConfig, EnvConfig, ModelConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.modules import hard_gates
from ucmar.strategies import build_policy

MODEL = ModelConfig(hidden=16, conv_channels=4, message_dim=16, quantiles=4)
ENV = EnvConfig(family="random", num_agents=4, size=8, max_steps=16,
                map_options={"density": 0.2})


def collect_and_recompute(gate_mode: str):
    """The rollout (flattened to transitions), the loss's filled minibatch and its log-ratio,
    and the policy."""
    torch.manual_seed(0)
    env = make_env_from_config(ENV, num_envs=2, seed=0, split="train")
    comm = replace(CommConfig(), gate_mode=gate_mode)
    policy = build_policy(comm, MODEL, env.core.observation_side)
    with torch.no_grad():  # an open and a closed gate both occur at this init
        policy.parts.gate.net[-1].bias.fill_(0.0)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        rollout = env.rollout(12, policy.actor, break_when_any_done=False)
    loss_fn = ppo_loss(policy, comm)
    loss_fn.make_value_estimator(gamma=0.99, lmbda=0.95)
    with torch.no_grad():
        loss_fn.value_estimator(rollout)
    reward_key = ("next", *keys.REWARD)
    flat = rollout.exclude("next").reshape(-1)
    flat.set(reward_key, rollout.get(reward_key).flatten(0, 1))
    captured = {}
    parent = loss_fn._log_weight

    def spy(tensordict, adv_shape):
        out = parent(tensordict, adv_shape)
        captured.update(filled=tensordict, log_weight=out[0].detach())
        return out

    loss_fn._log_weight = spy
    loss_fn(flat.clone())
    return flat, captured["filled"], captured["log_weight"].squeeze(-1), policy


def ratio_deviation(flat, log_weight) -> float:
    """The largest |pi_new / pi_old - 1| over the active agent-steps."""
    return float(((log_weight.exp() - 1).abs() * flat.get(keys.ACTIVE)).max())


@pytest.mark.parametrize("gate_mode", ["straight_through", "sampled"])
def test_ppo_ratio_is_one_on_the_rollouts_own_data(gate_mode):
    # sampled: the loss replays each stored draw, so it too recomputes the policy that acted
    flat, filled, log_weight, _ = collect_and_recompute(gate_mode)
    gate = flat.get(keys.GATE)[flat.get(keys.ACTIVE)]
    assert 0 < gate.mean() < 1  # both decisions were taken in the rollout
    # 1 up to float32 round-off of batched matmuls over another batch shape
    assert ratio_deviation(flat, log_weight) < 1e-6
    # the message weight in the loss is bitwise the one the rollout used
    assert torch.equal(filled.get(keys.GATE_WEIGHT), flat.get(keys.GATE_WEIGHT))


def test_old_soft_gate_evaluates_another_policy_in_the_loss():
    """The failure that the straight-through gate fixes: the rollout used g_hat, the loss g."""
    flat, filled, log_weight, _ = collect_and_recompute("soft")
    assert ratio_deviation(flat, log_weight) > 1e-4
    assert not torch.equal(filled.get(keys.GATE_WEIGHT), flat.get(keys.GATE_WEIGHT))


def test_message_weight_is_identical_in_training_and_execution():
    """For the same inputs: inside UcmarLoss's forward, under DETERMINISTIC and RANDOM, and
    with hard_gates, the weight that multiplies Msg is exactly the hard gate."""
    flat, filled, _, policy = collect_and_recompute("straight_through")
    inputs = flat.exclude(keys.GATE_WEIGHT, keys.GATE, keys.GATE_PROB)
    executed = []
    for kind in (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM):
        with set_exploration_type(kind), torch.no_grad():
            executed.append(policy.actor(inputs.clone()).get(keys.GATE_WEIGHT))
    with hard_gates(policy.parts.gate), torch.no_grad():
        executed.append(policy.actor(inputs.clone()).get(keys.GATE_WEIGHT))
    in_loss = filled.get(keys.GATE_WEIGHT)
    for weight in executed:
        assert torch.equal(weight, in_loss)
    assert torch.equal(in_loss, filled.get(keys.GATE))  # what the penalty and gate rate count


@pytest.mark.parametrize("gate_mode", ["straight_through", "soft"])
def test_teacher_scores_the_weight_the_policy_uses(gate_mode):
    """Where the gate is open the policy's logits are the teacher's logits_full (message at
    weight 1), where it is closed they are logits_obs: the teacher scores what is executed.
    In the old soft mode the collected policy saw g_hat * Msg, which the teacher never
    scores."""
    flat, filled, _, _ = collect_and_recompute(gate_mode)
    active = flat.get(keys.ACTIVE)
    opened = (flat.get(keys.GATE).squeeze(-1) > 0) & active
    closed = (flat.get(keys.GATE).squeeze(-1) == 0) & active
    collected = flat.get(keys.LOGITS)
    full, obs = filled.get(keys.LOGITS_FULL), filled.get(keys.LOGITS_OBS)
    assert opened.any() and closed.any()
    close_to_full = torch.allclose(collected[opened], full[opened], atol=1e-5)
    assert close_to_full == (gate_mode == "straight_through")
    assert torch.allclose(collected[closed], obs[closed], atol=1e-5) == (
        gate_mode == "straight_through")
