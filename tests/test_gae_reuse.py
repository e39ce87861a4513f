"""GAE reuses the values the collection wrote (issue 13): same advantages, fewer critic passes.

``OnePassGAE`` runs the value network only on the ``"next"`` of the steps where an episode
ended and of each row's last step when the rollout already holds ``state_value`` (what
``Policy.collection_policy`` writes); these tests check the advantages by hand on a tiny
case, against the full value pass (the estimator before issue 13) on real collected
rollouts of every kind of gate, and that the training loop no longer runs the critic over
the whole batch.
"""

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from ucmar import keys
from ucmar.config import comm_preset
from ucmar.envs.factory import make_env_from_config, with_policy_transforms
from ucmar.losses import OnePassGAE, UcmarLoss
from ucmar.modules import hard_gates
from ucmar.strategies import build_policy
from ucmar.training.loop import train

FEATURE = ("agents", "feature")


class FeatureValue(torch.nn.Module):
    """``V = feature``; records the batch size of every tensordict it is called on."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def forward(self, td):
        self.calls.append(tuple(td.batch_size))
        td.set(keys.STATE_VALUE, td.get(FEATURE).clone())
        return td


def _tiny_rollout(root_feature):
    """One row of T = 3 steps, N = 2 agents (values per agent as ``[agent 0, agent 1]``).

    Agent 0: rewards 1, 0, 2; its episode is truncated at t = 1 (done, not terminated:
    the env reset after it); t = 2 is the row's last step (the rollout ends, a truncation).
    Agent 1: rewards 1, 0, 0; reaches its goal at t = 0 (done and terminated), then is
    padding until the episode ends with the team's at t = 1.
    ``V(next)`` is 4 / 3 at t = 1 (the terminal observation) and 2 / 8 at t = 2; 99 at
    t = 0, which GAE must not read (agent 0 continues there and bootstraps from V at t = 1,
    agent 1 terminated).
    """
    t = torch.tensor
    per_agent = lambda rows: t(rows, dtype=torch.float32).reshape(1, 3, 2, 1)  # noqa: E731
    flags = lambda rows: t(rows).reshape(1, 3, 2, 1)  # noqa: E731
    return TensorDict({
        "agents": {"active": t([[[True, True], [True, False], [True, False]]]),
                   "feature": per_agent(root_feature)},
        "next": {
            "done": t([[[False], [True], [False]]]),
            "agents": {
                "active": t([[[True, False], [True, False], [True, False]]]),
                "feature": per_agent([[99.0, 99.0], [4.0, 3.0], [2.0, 8.0]]),
                "reward": per_agent([[1.0, 1.0], [0.0, 0.0], [2.0, 0.0]]),
                "done": flags([[False, True], [True, True], [False, False]]),
                "terminated": flags([[False, True], [False, False], [False, False]]),
            },
        },
    }, batch_size=[1, 3])


# gamma = lambda = 0.5; delta_t = r_t + gamma V(next_t) (1 - terminated_t) - V_t and
# A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}, with V = 0.5, 1.0, 0.25 (agent 0) and
# 0.5, 0, 0 (agent 1):
# agent 0: t=2: 2 + 0.5 * 2 - 0.25 = 2.75;  t=1: 0 + 0.5 * 4 - 1 = 1 (done: no A_2);
#          t=0: 1 + 0.5 * 1.0 - 0.5 = 1, plus 0.25 * A_1 = 1.25
# agent 1: t=2: 0 + 0.5 * 8 - 0 = 4;  t=1: 0 + 0.5 * 3 - 0 = 1.5 (done);
#          t=0: 1 - 0.5 = 0.5 (terminated: no bootstrap; done: no A_1)
STORED_V = [[0.5, 0.5], [1.0, 0.0], [0.25, 0.0]]
ADVANTAGE = [[1.25, 0.5], [1.0, 1.5], [2.75, 4.0]]
VALUE_TARGET = [[1.75, 1.0], [2.0, 1.5], [3.0, 4.0]]


def test_stored_values_are_used_and_only_the_rollout_ends_are_evaluated():
    # the network would say 100 at every step: a stored V must win over it
    batch = _tiny_rollout([[100.0, 100.0]] * 3)
    batch.set(keys.STATE_VALUE, torch.tensor(STORED_V).reshape(1, 3, 2, 1))
    net = FeatureValue()
    with torch.no_grad():
        OnePassGAE(gamma=0.5, lmbda=0.5, value_network=net)(batch)
    assert net.calls == [(2,)]  # one pass, on the "next" of t = 1 (episode end) and t = 2
    torch.testing.assert_close(batch.get(keys.ADVANTAGE)[0, ..., 0], torch.tensor(ADVANTAGE))
    torch.testing.assert_close(batch.get(keys.VALUE_TARGET)[0, ..., 0],
                               torch.tensor(VALUE_TARGET))


def test_without_stored_values_the_steps_get_one_pass_of_their_own():
    batch = _tiny_rollout(STORED_V)  # V from the network = the values stored above
    net = FeatureValue()
    with torch.no_grad():
        OnePassGAE(gamma=0.5, lmbda=0.5, value_network=net)(batch)
    assert net.calls == [(1, 3), (2,)]
    torch.testing.assert_close(batch.get(keys.ADVANTAGE)[0, ..., 0], torch.tensor(ADVANTAGE))
    torch.testing.assert_close(batch.get(keys.VALUE_TARGET)[0, ..., 0],
                               torch.tensor(VALUE_TARGET))


def _collect(cfg):
    """One batch of ``cfg`` as the training loop collects it (2 envs x 32 steps)."""
    torch.manual_seed(0)
    base = make_env_from_config(cfg.env, num_envs=2, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, base.core.observation_side,
                          base.core.observation_channels)
    env = with_policy_transforms(base, policy.parts.core)
    collector = Collector(env, policy.collection_policy(), frames_per_batch=64,
                          total_frames=64, reset_at_each_iter=True,
                          exploration_type=ExplorationType.RANDOM,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    return policy, batch


CASES = {  # every gate kind: constant, student (both modes), random and IC3Net draws, a GRU
    "none": {}, "ucmar": {}, "tarmac": {}, "random": {}, "ic3net": {},
    "ucmar-soft": {"comm": {"gate_mode": "soft"}},
    "ic3net-gru": {"model": {"recurrent": "gru"}},
}


def _case_config(tiny, case):
    cfg = tiny(comm=comm_preset(case.split("-")[0]))
    changes = CASES[case]
    return replace(cfg, comm=replace(cfg.comm, **changes.get("comm", {})),
                   model=replace(cfg.model, **changes.get("model", {})))


@pytest.mark.parametrize("case", sorted(CASES))
def test_reused_values_give_the_advantages_of_the_full_value_pass(tiny, case):
    policy, batch = _collect(_case_config(tiny, case))
    assert batch.get(("next", "done")).any()  # max_steps 16 < 32: episode ends inside rows
    # the critic's input at collection (RANDOM) is what the estimator computes (outside any
    # exploration type): the stored V is the value of a fresh trunk -> critic pass
    with torch.no_grad():
        fresh = policy.value(batch.exclude(keys.STATE_VALUE).clone()).get(keys.STATE_VALUE)
    torch.testing.assert_close(batch.get(keys.STATE_VALUE), fresh, rtol=0, atol=1e-6)

    loss = UcmarLoss(policy.actor, policy.critic, value_network=policy.value)
    loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    reused, full = batch.clone(), batch.exclude(keys.STATE_VALUE).clone()
    with torch.no_grad():
        rng = torch.get_rng_state()
        loss.value_estimator(reused)
        rng_reused = torch.get_rng_state()
        torch.set_rng_state(rng)
        loss.value_estimator(full)  # the estimator before issue 13: a pass over every step
    # the same draws at the episode ends (random / IC3Net gates), none over the steps
    assert torch.equal(rng_reused, torch.get_rng_state())
    for key in (keys.ADVANTAGE, keys.VALUE_TARGET, ("next", *keys.STATE_VALUE)):
        torch.testing.assert_close(reused.get(key), full.get(key), rtol=1e-5, atol=1e-6)


def test_soft_gate_check_tells_the_phases_apart(tiny):
    """The comparison above can fail: with ``gate_mode=soft`` the value under execution
    mode (hard gate, weight ``g``) is not the stored one (weight ``g_hat``)."""
    policy, batch = _collect(_case_config(tiny, "ucmar-soft"))
    with torch.no_grad(), hard_gates(policy.parts.gate):
        hard = policy.value(batch.exclude(keys.STATE_VALUE).clone()).get(keys.STATE_VALUE)
    assert (batch.get(keys.STATE_VALUE) - hard).abs().max() > 1e-4


def test_training_runs_the_critic_only_on_the_rollout_ends(tiny, monkeypatch):
    cfg = tiny(comm=comm_preset("ucmar"))
    seen = []
    original = OnePassGAE._call_value_nets

    def spy(self, data, *args, value_net=None, **kwargs):
        net = self.value_network if value_net is None else value_net
        hook = net.register_forward_hook(lambda m, a, out: seen.append(tuple(a[0].batch_size)))
        try:
            return original(self, data, *args, value_net=value_net, **kwargs)
        finally:
            hook.remove()

    monkeypatch.setattr(OnePassGAE, "_call_value_nets", spy)
    train(cfg)
    iterations = cfg.algo.total_frames // (cfg.algo.num_envs * cfg.algo.rollout_steps)
    assert len(seen) == iterations  # one critic pass per iteration ...
    assert all(len(shape) == 1 and shape[0] < cfg.algo.num_envs * cfg.algo.rollout_steps
               for shape in seen)  # ... over the ends only, never the (B, T) batch
