"""Kickstarting (``algo.beta_clone``, ``ucmar.losses.kickstart``): the KL to a frozen
reference on hand-built minibatches, its gradient, the frozen copy, and PPO after cloning
keeping the cloned policy as its reference."""

import math
from dataclasses import replace

import pytest
import torch
from helpers import tiny_config
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch.distributions import Categorical
from torchrl.modules import ProbabilisticActor

from ucmar import keys, run_files
from ucmar.config import ConfigError, ImitationConfig, validate
from ucmar.losses import KickstartLoss, UcmarLoss
from ucmar.training import loop
from ucmar.training.checkpoint import load_checkpoint

REF_IN = keys.agents("ref_logits_in")
LOGITS_IN = keys.agents("logits_in")


def actor_reading(key, module=None):
    """An actor whose logits are ``module`` (identity by default) of the entry ``key``."""
    net = TensorDictModule(module or (lambda x: x), in_keys=[key], out_keys=[keys.LOGITS])
    return ProbabilisticActor(TensorDictSequential(net), in_keys=[keys.LOGITS],
                              out_keys=[keys.ACTION], distribution_class=Categorical,
                              return_log_prob=True, log_prob_key=keys.SAMPLE_LOG_PROB)


def filled(current, reference, active):
    """One step of agents whose current logits are ``current`` and whose reference logits
    are ``reference`` (what the reference actor reads)."""
    n = len(current)
    return TensorDict({"agents": TensorDict({
        "logits": torch.tensor([current], dtype=torch.float32, requires_grad=True),
        "ref_logits_in": torch.tensor([reference], dtype=torch.float32),
        "active": torch.tensor([active]),
    }, [1, n])}, [1])


def test_the_term_is_beta_times_the_mean_kl_over_active_agents():
    """Reference (0.75, 0.25) against a uniform policy: KL = 0.75 ln 1.5 + 0.25 ln 0.5 =
    0.130812; identical policies: 0; an inactive agent with any difference: left out."""
    kl = 0.75 * math.log(1.5) + 0.25 * math.log(0.5)
    ref = [math.log(0.75), math.log(0.25)]
    td = filled([[0.0, 0.0], [0.3, -0.2], [5.0, -5.0]], [ref, [0.3, -0.2], [0.0, 0.0]],
                [True, True, False])
    out = KickstartLoss(actor_reading(REF_IN), beta=2.0)(td)
    assert out["kl_reference"].item() == pytest.approx(kl / 2, abs=1e-6)
    assert out["loss_kickstart"].item() == pytest.approx(2.0 * kl / 2, abs=1e-6)


def test_its_gradient_pulls_the_logits_towards_the_reference():
    """d KL(p || softmax(z)) / dz = softmax(z) - p: at z = 0 and p = (0.75, 0.25) that is
    (-0.25, +0.25), times beta over the one active agent."""
    ref = [math.log(0.75), math.log(0.25)]
    td = filled([[0.0, 0.0]], [ref], [True])
    out = KickstartLoss(actor_reading(REF_IN), beta=0.5)(td)
    out["loss_kickstart"].backward()
    grad = td.get(keys.LOGITS).grad
    assert torch.allclose(grad, torch.tensor([[[-0.125, 0.125]]]), atol=1e-6)


def test_the_reference_is_a_frozen_copy():
    linear = torch.nn.Linear(2, 2)
    original = actor_reading(REF_IN, linear)
    term = KickstartLoss(original, beta=1.0)
    before = [p.clone() for p in term.reference.parameters()]
    with torch.no_grad():
        linear.weight.add_(1.0)  # the trained actor moves on
    assert all(torch.equal(a, b) for a, b in zip(before, term.reference.parameters()))
    assert not any(p.requires_grad for p in term.reference.parameters())
    with pytest.raises(ValueError, match="beta=0 is not valid"):
        KickstartLoss(original, beta=0)


def test_ucmar_loss_adds_the_term_to_what_it_sums():
    critic = TensorDictModule(lambda q: (q, q.mean(-1, keepdim=True), q.amax(-1, keepdim=True)
                                         - q.amin(-1, keepdim=True)),
                              in_keys=[keys.agents("q_in")],
                              out_keys=[keys.QUANTILES, keys.STATE_VALUE, keys.VALUE_UNCERTAINTY])
    actor = actor_reading(LOGITS_IN)
    ref = [math.log(0.75), math.log(0.25)]
    td = TensorDict({"agents": TensorDict({
        "logits_in": torch.zeros(1, 1, 2), "ref_logits_in": torch.tensor([[ref]]),
        "action": torch.zeros(1, 1, dtype=torch.long),
        "sample_log_prob": torch.full((1, 1), math.log(0.5)),
        "advantage": torch.zeros(1, 1, 1), "value_target": torch.zeros(1, 1, 1),
        "q_in": torch.zeros(1, 1, 2), "active": torch.ones(1, 1, dtype=torch.bool),
        "gate_prob": torch.zeros(1, 1, 1)}, [1, 1])}, [1])
    loss = UcmarLoss(actor, critic, value_network=critic, beta_e=0.0, normalize_advantage=False,
                     kickstart=KickstartLoss(actor_reading(REF_IN), beta=1.0))
    out = loss(td)
    kl = 0.75 * math.log(1.5) + 0.25 * math.log(0.5)
    assert out["loss_kickstart"].item() == pytest.approx(kl, abs=1e-6)
    without = UcmarLoss(actor, critic, value_network=critic, beta_e=0.0,
                        normalize_advantage=False)(td)
    assert UcmarLoss.total(out).item() == pytest.approx(UcmarLoss.total(without).item() + kl,
                                                        abs=1e-6)


def cloned_then_ppo(tmp_path, name, frames, beta):
    cfg = tiny_config(tmp_path / name)
    icfg = ImitationConfig(episodes=3, epochs=2, minibatch=4, cache=None)
    cfg = replace(cfg, algo=replace(cfg.algo, total_frames=frames, beta_clone=beta,
                                    imitation=icfg))
    return replace(cfg, env=replace(cfg.env, on_target="nothing", collision_system="soft"))


def test_ppo_after_cloning_keeps_the_cloned_policy_as_its_reference(tmp_path):
    cloned = cloned_then_ppo(tmp_path, "cloned", 0, 0.0)
    loop.train(cloned)
    tuned = cloned_then_ppo(tmp_path, "tuned", 64, 1.0)
    policy, row = loop.train(tuned)
    state = load_checkpoint(tmp_path / "tuned" / run_files.CHECKPOINT)
    clone = load_checkpoint(tmp_path / "cloned" / run_files.CHECKPOINT)["policy"]
    reference = state["reference"]
    # the reference holds the actor's entries of the policy as cloning left it
    actor_keys = policy.actor.state_dict().keys()
    assert reference.keys() == actor_keys
    owner = {id(t): k for k, t in policy.state_dict(keep_vars=True).items()}
    for key, tensor in policy.actor.state_dict(keep_vars=True).items():
        assert torch.equal(reference[key], clone[owner[id(tensor)]]), key
    assert row["kl_reference"] >= 0.0 and "loss_kickstart" in row
    moved = any(not torch.equal(reference[k], v) for k, v in policy.actor.state_dict().items())
    assert moved  # PPO trained the policy away from it, a little


@pytest.mark.parametrize("frames, episodes", [(128, 0), (0, 3)])
def test_beta_clone_without_ppo_after_cloning_is_refused_by_name(tmp_path, frames, episodes):
    cfg = tiny_config(tmp_path)
    cfg = replace(cfg, algo=replace(cfg.algo, total_frames=frames, beta_clone=1.0,
                                    imitation=replace(cfg.algo.imitation, episodes=episodes)))
    with pytest.raises(ConfigError, match="algo.beta_clone=1.0 is not valid"):
        validate(cfg)
