"""CloningLoss (behaviour cloning as a TorchRL loss): its terms against the formulas, the one
quantile critic term it shares with UcmarLoss, the gate's training mode, its keys and its
refusals; and the teacher as a part of the loss, not of the policy."""

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.objectives import LossModule

from ucmar import keys
from ucmar.config import AlgoConfig, CommConfig, ImitationConfig, ModelConfig, comm_preset
from ucmar.losses import CloningLoss, TeacherGateLoss, UcmarLoss
from ucmar.masking import masked_mean
from ucmar.strategies import build_policy, build_teacher
from ucmar.training.imitation import cloning_loss

MODEL = ModelConfig(hidden=16, conv_channels=4, message_dim=16, quantiles=4)


def demonstrations(m=6, n=4, seed=0):
    """``m`` env steps of ``n`` agents on 11x11 views: observations, positions, the expert's
    actions, returns, and one finished agent per step (agent ``t mod n`` at step ``t``)."""
    g = torch.Generator().manual_seed(seed)
    active = torch.ones(m, n, dtype=torch.bool)
    active[torch.arange(m), torch.arange(m) % n] = False
    agents = TensorDict({
        "observation": (torch.rand(m, n, 3, 11, 11, generator=g) > 0.7).float(),
        "position": torch.randint(0, 6, (m, n, 2), generator=g),
        "goal": torch.randint(0, 6, (m, n, 2), generator=g),
        "active": active,
        "expert_action": torch.randint(0, 5, (m, n), generator=g),
        "value_target": torch.rand(m, n, 1, generator=g),
    }, [m, n])
    return TensorDict({"agents": agents}, [m])


def policy_of(name="ucmar", **comm):
    torch.manual_seed(0)
    return build_policy(replace(comm_preset(name), **comm), MODEL, 11)


def test_cloning_terms_are_the_formulas():
    policy = policy_of()
    loss_fn = CloningLoss(policy.actor, policy.critic, kappa=0.05, beta_v=0.25)
    assert isinstance(loss_fn, LossModule)
    td = demonstrations()
    out = loss_fn(td.clone())
    active, expert = td.get(keys.ACTIVE), td.get(keys.EXPERT_ACTION)
    with torch.no_grad():  # the same pass by hand: trunk -> head, then the critic
        filled = policy.parts.head(policy.parts.trunk(td.clone()))
        logits = filled.get(keys.LOGITS)
        policy.critic(filled)
    torch.testing.assert_close(out["loss_bc"], F.cross_entropy(logits[active], expert[active]))
    accuracy = (logits.argmax(-1) == expert)[active].float().mean()
    torch.testing.assert_close(out["accuracy"], accuracy)
    # the critic term: 0.25 x the mean over active agents of UcmarLoss.loss_critic's own
    # per-agent-step term (one implementation, quantile_critic_loss)
    ppo = UcmarLoss(policy.actor, policy.critic, beta_v=1.0, kappa=0.05)
    per_step = ppo.loss_critic(filled.set(keys.VALUE_TARGET, td.get(keys.VALUE_TARGET)))[0]
    critic_error = masked_mean(per_step.squeeze(-1), active)
    torch.testing.assert_close(out["critic_error"], critic_error.detach())
    torch.testing.assert_close(out["loss_critic"], 0.25 * critic_error)
    assert list(out.keys()) == ["loss_bc", "loss_critic", "critic_error", "accuracy"]
    torch.testing.assert_close(CloningLoss.total(out), out["loss_bc"] + out["loss_critic"])
    CloningLoss.total(out).backward()
    assert all(p.grad is not None for p in policy.critic.parameters())
    # no critic: no critic term
    no_critic = CloningLoss(policy.actor, None)(td.clone())
    assert "loss_critic" not in no_critic.keys() and "critic_error" not in no_critic.keys()


def test_the_message_terms_and_the_gate_targets():
    policy = policy_of()
    parts = policy.parts
    icfg = ImitationConfig(message_dropout=0.5, gate_score="gain")
    loss_fn = cloning_loss(policy, icfg, kappa=0.05, beta_v=0.5, beta_g=2.0)
    td = demonstrations()
    out = loss_fn(td.clone())
    # the loss terms in the order they are summed: the gate's, the cloning's, the critic's
    assert [k for k in out.keys() if k.startswith("loss_")] == ["loss_gate", "loss_bc",
                                                               "loss_critic"]
    torch.testing.assert_close(out["loss_gate"], 2.0 * out["gate_error"])
    for key in ("cross_entropy_full", "cross_entropy_obs", "gate_target_rate", "gate_rate"):
        assert out[key].shape == () and torch.isfinite(out[key]), key
    active, expert = td.get(keys.ACTIVE), td.get(keys.EXPERT_ACTION)
    with torch.no_grad():
        filled = parts.trunk(td.clone())
        z_obs = filled.get(keys.Z_OBS)
        full = parts.head.logits(parts.fusion.fuse(z_obs, filled.get(keys.MESSAGE)))
    torch.testing.assert_close(out["cross_entropy_full"],
                               F.cross_entropy(full[active], expert[active]))
    CloningLoss.total(out).backward()
    assert any(p.grad.abs().sum() > 0 for p in parts.gate.parameters())


def test_the_communication_cost_trains_the_gate_through_the_cross_entropy():
    """``beta_c`` (Eq. 38 while cloning): ``loss_comm = beta_c * mean(g_hat)`` over active
    agents, ``g_hat = G_phi(z_obs)``; its gradient adds ``beta_c`` times that of the mean to
    the cross-entropy's, which reaches ``G_phi`` through the straight-through weight."""
    policy = policy_of()
    gate = policy.parts.gate
    td = demonstrations()
    active = td.get(keys.ACTIVE)

    def gate_grads(beta_c):
        loss_fn = cloning_loss(policy, ImitationConfig(beta_c=beta_c), kappa=0.05, beta_v=0.5)
        policy.zero_grad()
        out = loss_fn(td.clone())
        CloningLoss.total(out).backward()
        return out, [p.grad.clone() for p in gate.parameters()]

    out, with_cost = gate_grads(0.3)
    _, without = gate_grads(0.0)
    with torch.no_grad():
        z_obs = policy.parts.trunk(td.clone()).get(keys.Z_OBS)
    g_hat = gate.prob(z_obs).squeeze(-1)  # (M, N): the gate reads z_obs alone (Eq. 21)
    mean_active = g_hat[active].sum() / active.sum()  # 18 active of 24 agent-steps
    torch.testing.assert_close(out["loss_comm"], 0.3 * mean_active.detach())
    torch.testing.assert_close(out["gate_rate"], (g_hat > gate.threshold)[active].float().mean())
    assert [k for k in out.keys() if k.startswith("loss_")] == ["loss_comm", "loss_bc",
                                                               "loss_critic"]
    # the cross-entropy alone moves G_phi (straight-through), and the cost adds exactly its
    # own gradient: d(0.3 * mean g_hat) / d phi
    assert any(g.abs().sum() > 0 for g in without)
    expected = torch.autograd.grad(0.3 * mean_active, list(gate.parameters()))
    for a, b, e in zip(with_cost, without, expected):
        torch.testing.assert_close(a - b, e)
    # no cost: no term, and the losses of before
    assert "loss_comm" not in cloning_loss(policy, ImitationConfig(), kappa=0.05,
                                           beta_v=0.5)(td.clone()).keys()


def test_the_focal_loss_weighs_each_label_by_what_the_clone_misses():
    """``focal_gamma = g``: ``loss_bc = mean((1 - p)^g * -log p)``, ``p = pi(a*)``. With the
    actor's logits replaced by hand-set ones: p = 1/2 and p = 4/5 give
    ((1/2)^2 ln 2 + (1/5)^2 ln(5/4)) / 2 at g = 2."""
    policy = policy_of()
    td = demonstrations(m=1, n=2)
    td.get("agents").set("active", torch.ones(1, 2, dtype=torch.bool))
    td.get("agents").set("expert_action", torch.tensor([[0, 1]]))
    hand = torch.log(torch.tensor([[[1.0, 1.0, 0.0, 0.0, 0.0],     # p(a*=0) = 1/2
                                    [0.25, 4.0, 0.75, 0.0, 0.0]]]))  # p(a*=1) = 4/5
    loss_fn = CloningLoss(policy.actor, None, focal_gamma=2.0)
    loss_fn.actor_network.get_dist_params = lambda t: t.set(keys.LOGITS, hand)
    out = loss_fn(td)
    expected = (0.25 * math.log(2) + 0.04 * math.log(5 / 4)) / 2
    assert math.isclose(float(out["loss_bc"]), expected, rel_tol=1e-5)
    assert math.isclose(float(out["cross_entropy"]), (math.log(2) + math.log(5 / 4)) / 2,
                        rel_tol=1e-5)
    plain = CloningLoss(policy.actor, None)
    plain.actor_network.get_dist_params = lambda t: t.set(keys.LOGITS, hand)
    assert math.isclose(float(plain(td)["loss_bc"]), float(out["cross_entropy"]), rel_tol=1e-6)


def test_the_actor_runs_as_it_collects():
    """``deterministic_sampling_mode`` is RANDOM: a soft student gate weighs the message by
    ``g_hat`` (training), not by the hard ``g`` (execution, a stock LossModule's mode)."""
    policy = policy_of(gate_mode="soft")
    td = demonstrations()
    CloningLoss(policy.actor, policy.critic)(td)
    torch.testing.assert_close(td.get(keys.GATE_WEIGHT),
                               td.get(keys.GATE_PROB) * td.get(keys.ACTIVE).unsqueeze(-1))
    assert not torch.equal(td.get(keys.GATE_WEIGHT), td.get(keys.GATE))


def test_set_keys_and_defaults():
    policy = policy_of()
    loss_fn = CloningLoss(policy.actor, policy.critic)
    assert (loss_fn.kappa, loss_fn.beta_v, loss_fn.beta_g) == (
        AlgoConfig.kappa, AlgoConfig.beta_v, AlgoConfig.beta_g)
    td = demonstrations()
    expected = loss_fn(td.clone())["loss_bc"]
    renamed = keys.agents("planner_action")
    td.rename_key_(keys.EXPERT_ACTION, renamed)
    loss_fn.set_keys(expert_action=renamed)
    torch.testing.assert_close(loss_fn(td)["loss_bc"], expected)


def test_refusals_name_the_value():
    policy = policy_of()
    with pytest.raises(ValueError, match="gate_score='entropy' is not valid"):
        CloningLoss(policy.actor, policy.critic, gate_score="entropy", head=policy.parts.head,
                    fusion=policy.parts.fusion, gate=policy.parts.gate)
    with pytest.raises(ValueError, match="needs head= and fusion="):
        CloningLoss(policy.actor, policy.critic, message_dropout=0.5)
    with pytest.raises(ValueError, match="focal_gamma=-1.0"):
        CloningLoss(policy.actor, policy.critic, focal_gamma=-1.0)
    for bad in ({"beta_c": -0.1}, {"beta_c": 0.1, "message_dropout": 0.5}):
        with pytest.raises(ValueError, match=f"beta_c={bad['beta_c']!r}"):
            CloningLoss(policy.actor, policy.critic, head=policy.parts.head,
                        fusion=policy.parts.fusion, gate=policy.parts.gate, **bad)
    with pytest.raises(ValueError, match="gate_score='gain' needs gate="):
        CloningLoss(policy.actor, policy.critic, gate_score="gain", head=policy.parts.head,
                    fusion=policy.parts.fusion)


def test_the_teacher_is_a_part_of_the_loss_not_of_the_policy():
    policy = policy_of()
    assert not hasattr(policy, "teacher")
    # the state dict is the one checkpoints have always held
    assert {name.split(".")[0] for name in policy.state_dict()} == {"actor", "critic", "value"}
    teacher = build_teacher(CommConfig(), policy.parts)
    assert isinstance(teacher, TeacherGateLoss) and list(teacher.parameters()) == []
    assert teacher.percentile == CommConfig().teacher.percentile
    assert build_teacher(comm_preset("always"), policy_of("always").parts) is None
    loss_fn = UcmarLoss(policy.actor, policy.critic, teacher=teacher)
    assert loss_fn.teacher is teacher
    assert (loss_fn.kappa, loss_fn.beta_v, loss_fn.beta_g, loss_fn.beta_c) == (
        AlgoConfig.kappa, AlgoConfig.beta_v, AlgoConfig.beta_g, AlgoConfig.beta_c)
