"""Truncated BPTT in training: the sequences the loop cuts, what the loss recomputes on them
against what the collector stored, and the config checks of ``algo.bptt_length``.

A recurrent policy collects one rollout the way the training loop does (TorchRL's
``Collector``, ``reset_at_each_iter=True``) on episodes of 5 steps, so that a rollout of 12
steps holds episode starts (``is_init``) inside its chunks of 6.
"""

from dataclasses import replace

import pytest
import torch
from helpers import ppo_loss
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from ucmar import keys
from ucmar.config import (
    AlgoConfig,
    ConfigError,
    EnvConfig,
    ExperimentConfig,
    ModelConfig,
    comm_preset,
    validate,
)
from ucmar.envs.factory import make_env_from_config, with_policy_transforms
from ucmar.losses import UcmarLoss
from ucmar.strategies import build_policy
from ucmar.training import minibatches

ENV = EnvConfig(family="random", num_agents=3, size=8, max_steps=5, map_options={"density": 0.2})
ENVS, STEPS, LENGTH = 2, 12, 6


def collect(strategy: str, cell: str):
    """A policy and one ``(ENVS, STEPS)`` rollout it collected (value estimates included)."""
    torch.manual_seed(0)
    model = ModelConfig(hidden=8, conv_channels=4, message_dim=8, quantiles=4, recurrent=cell)
    base = make_env_from_config(ENV, num_envs=ENVS, seed=0, split="train")
    comm = comm_preset(strategy)
    policy = build_policy(comm, model, base.core.observation_side)
    env = with_policy_transforms(base, policy.parts.core)
    collector = Collector(env, policy.actor, frames_per_batch=ENVS * STEPS,
                          total_frames=ENVS * STEPS, reset_at_each_iter=True,
                          exploration_type=ExplorationType.RANDOM,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    loss_fn = ppo_loss(policy, comm, beta_e=0.0)
    loss_fn.make_value_estimator(gamma=0.99, lmbda=0.95)
    with torch.no_grad():
        loss_fn.value_estimator(batch)
    return policy, loss_fn, batch


def test_sequences_are_consecutive_steps_of_one_env():
    """Step ``t`` of env ``e`` carries ``100 e + t``: chunk ``2 e + j`` is ``6 j ... 6 j + 5``."""
    step = (100 * torch.arange(ENVS).unsqueeze(1) + torch.arange(STEPS)).float()
    batch = TensorDict({"step": step, "next": {"agents": {"reward": step.reshape(ENVS, STEPS, 1, 1)
                                                          .expand(ENVS, STEPS, 3, 1)}}},
                       [ENVS, STEPS])
    chunks = minibatches.sequences(batch, LENGTH)
    assert chunks.shape == (4, 6)
    assert chunks.get("step").tolist() == [[0, 1, 2, 3, 4, 5], [6, 7, 8, 9, 10, 11],
                                           [100, 101, 102, 103, 104, 105],
                                           [106, 107, 108, 109, 110, 111]]
    assert chunks.get(("next", "agents", "reward"))[3, 2, 1, 0].item() == 108
    with pytest.raises(ValueError, match="length=5"):
        minibatches.sequences(batch, 5)


def test_shuffled_keeps_every_sequence_whole_and_in_order():
    data = TensorDict({"step": torch.arange(24).reshape(4, 6)}, [4, 6])
    torch.manual_seed(0)
    seen = [mb.get("step") for mb in minibatches.shuffled(data, 2)]
    assert [mb.shape for mb in seen] == [(2, 6), (2, 6)]
    rows = sorted(row.tolist() for mb in seen for row in mb)
    assert rows == data.get("step").tolist()  # each row once, whole, in order


@pytest.mark.parametrize(("strategy", "cell"), [("none", "gru"), ("ic3net", "lstm")])
def test_recomputed_states_equal_the_stored_ones_across_resets(strategy, cell):
    """Running the core through each chunk from the state stored at its first step gives
    back, step by step, the states the collector stored (with the same parameters), also
    after an episode start inside the chunk; the recomputed log-prob of the joint action
    (IC3Net: action and gate) is the stored one, so every PPO ratio is 1."""
    policy, _, batch = collect(strategy, cell)
    chunks = minibatches.sequences(batch, LENGTH)
    is_init = chunks.get(keys.IS_INIT).squeeze(-1)
    assert is_init[:, 1:].any(), "the test needs an episode start inside a chunk"
    stored = {k: batch.get(("next", *k)).reshape(*chunks.shape, *batch.get(k).shape[2:])
              for k in policy.parts.core.state_keys}
    # the collector's own check: the state each step read is the one the previous wrote,
    # or zeros at an episode start
    hidden = batch.get(keys.HIDDEN)
    written = batch.get(("next", *keys.HIDDEN))
    starts = batch.get(keys.IS_INIT).squeeze(-1)
    continues = ~starts[:, 1:]
    torch.testing.assert_close(hidden[:, 1:][continues], written[:, :-1][continues])
    assert hidden[starts].abs().max().item() == 0.0

    with torch.no_grad(), policy.parts.core.over_time():
        recomputed = policy.actor(chunks.clone())
    for key, value in stored.items():
        torch.testing.assert_close(recomputed.get(("next", *key)), value, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(recomputed.get(keys.Z_OBS), stored[keys.HIDDEN],
                               rtol=1e-5, atol=1e-6)
    actions = torch.distributions.Categorical(logits=recomputed.get(keys.LOGITS))
    log_prob = actions.log_prob(chunks.get(keys.ACTION))
    stored_log_prob = chunks.get(keys.SAMPLE_LOG_PROB)
    torch.testing.assert_close(log_prob, stored_log_prob, rtol=1e-5, atol=1e-5)


def _grads(policy, loss_fn, minibatch):
    """The losses, and the gradients of every parameter of the policy, by module."""
    policy.zero_grad()
    losses = loss_fn(minibatch.clone())
    UcmarLoss.total(losses).backward()
    parts = {"head": policy.parts.head, "core": policy.parts.core, "all": policy}
    grads = {name: [p.grad.clone() if p.grad is not None else torch.zeros_like(p)
                    for p in module.parameters()] for name, module in parts.items()}
    return losses, grads


def test_bptt_changes_only_the_gradient_through_time():
    """At the collecting parameters the states recomputed through time equal the stored ones,
    so the loss on (4, 6) chunks equals the loss on the same 24 transitions flat, and so do
    the gradients of everything after the core (the head); the core's gradient differs by
    the terms that flow back through earlier steps. With chunks of 1 step (bptt_length=1)
    the gradients are those of the flat minibatch: one-step backpropagation."""
    policy, loss_fn, batch = collect("none", "gru")
    flat = minibatches.transitions(batch)
    one_step, flat_grads = _grads(policy, loss_fn, flat)
    bptt, bptt_grads = _grads(policy, loss_fn, minibatches.sequences(batch, LENGTH))
    for name in ("loss_objective", "loss_critic"):
        torch.testing.assert_close(bptt.get(name), one_step.get(name), rtol=1e-5, atol=1e-6)
    for new, old in zip(bptt_grads["head"], flat_grads["head"]):
        assert old.abs().max() > 0
        torch.testing.assert_close(new, old, rtol=1e-4, atol=1e-6)
    change = max((new - old).abs().max().item()
                 for new, old in zip(bptt_grads["core"], flat_grads["core"]))
    scale = max(old.abs().max().item() for old in flat_grads["core"])
    assert scale > 0 and change > 1e-2 * scale

    _, length_one = _grads(policy, loss_fn, minibatches.sequences(batch, 1))
    for new, old in zip(length_one["all"], flat_grads["all"]):
        torch.testing.assert_close(new, old, rtol=1e-5, atol=1e-7)


def _config(**algo) -> ExperimentConfig:
    return ExperimentConfig(model=ModelConfig(recurrent="gru"),
                            algo=replace(AlgoConfig(), **algo))


@pytest.mark.parametrize("value", [0, -3])
def test_bptt_length_below_one_is_refused(value):
    with pytest.raises(ConfigError, match=rf"algo.bptt_length={value} is not valid; expected an "
                                          r"integer >= 1"):
        validate(_config(bptt_length=value))
    with pytest.raises(ConfigError, match=rf"algo.bptt_length={value}"):  # feed-forward too
        validate(replace(_config(bptt_length=value), model=ModelConfig()))


def test_bptt_length_must_cut_the_rollout_into_whole_chunks():
    with pytest.raises(ConfigError, match=r"algo.bptt_length=24 is not valid with "
                                          r"algo.rollout_steps=64; expected a divisor"):
        validate(_config(bptt_length=24))
    validate(replace(_config(bptt_length=24), model=ModelConfig()))  # no core: not used
    validate(_config(bptt_length=1000))  # longer than the rollout: the whole rollout
    validate(_config(bptt_length=32))


def test_more_minibatches_than_chunks_is_refused():
    # 2 envs x 64 steps / 32 = 4 chunks
    validate(_config(num_envs=2, bptt_length=32, minibatches=4))
    with pytest.raises(ConfigError, match=r"algo.minibatches=5 is not valid with a recurrent "
                                          r"core; expected at most .* = 4"):
        validate(_config(num_envs=2, bptt_length=32, minibatches=5))
