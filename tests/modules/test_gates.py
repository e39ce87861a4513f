import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.modules import (
    ConstantGate,
    IC3NetGate,
    RandomGate,
    StudentGate,
    execution_mode,
)
from ucmar.strategies import build_strategy


def z_td(z, active=None):
    lead = z.shape[:-1]
    fields = {"z_obs": z}
    if active is not None:
        fields["active"] = active
    return TensorDict({"agents": TensorDict(fields, list(lead))}, list(lead[:-1]))


def as_transition(td):
    """``td`` as a stored transition: it holds the step's outcome, ("next", reward)."""
    out = td.clone()
    out.set(("next", *keys.REWARD), torch.zeros(*td.get(keys.Z_OBS).shape[:-1], 1))
    return out


def constant_student(bias, threshold=0.5, hard=None, mode="straight_through"):
    gate = StudentGate(d=4, hidden=3, threshold=threshold, hard=hard, mode=mode)
    with torch.no_grad():
        gate.net[-1].weight.zero_()
        gate.net[-1].bias.fill_(bias)
    return gate


def test_exploration_type_default_is_none_and_resolution():
    # torchrl 0.15: no exploration type outside set_exploration_type
    from torchrl.envs.utils import exploration_type

    assert exploration_type() is None
    assert execution_mode(None) is False
    for kind, hard in [
        (ExplorationType.DETERMINISTIC, True),
        (ExplorationType.MODE, True),
        (ExplorationType.MEAN, True),
        (ExplorationType.RANDOM, False),
    ]:
        with set_exploration_type(kind):
            assert execution_mode(None) is hard
            assert execution_mode(True) is True and execution_mode(False) is False


def test_student_hard_gate_is_threshold_rule():
    z = torch.randn(2, 3, 4)
    # sigmoid(0) = 0.5 is not > 0.5: closed; sigmoid(0.1) > 0.5: open
    for bias, expected in [(0.0, 0.0), (0.1, 1.0), (-0.1, 0.0)]:
        td = constant_student(bias)(z_td(z))
        assert torch.allclose(
            td.get(keys.GATE_PROB), torch.full((2, 3, 1), 1 / (1 + math.exp(-bias)))
        )
        assert torch.equal(td.get(keys.GATE), torch.full((2, 3, 1), expected))
    td = constant_student(0.0, threshold=0.4)(z_td(z))  # 0.5 > 0.4
    assert td.get(keys.GATE).eq(1).all()


def test_student_threshold_rule_random_net():
    torch.manual_seed(0)
    gate = StudentGate(d=4, hard=True)
    td = gate(z_td(torch.randn(50, 4) * 3))
    prob = td.get(keys.GATE_PROB)
    assert torch.equal(td.get(keys.GATE), (prob > 0.5).float())
    assert torch.equal(td.get(keys.GATE_WEIGHT), td.get(keys.GATE))


def test_soft_mode_weight_soft_in_training_hard_in_execution():
    z = torch.randn(2, 3, 4)
    gate = constant_student(0.3, mode="soft")  # g_hat = sigmoid(0.3) ~ 0.574, gate 1
    soft = gate(z_td(z)).get(keys.GATE_WEIGHT)
    assert torch.allclose(soft, torch.full_like(soft, 1 / (1 + math.exp(-0.3))))
    with set_exploration_type(ExplorationType.RANDOM):
        assert torch.equal(gate(z_td(z)).get(keys.GATE_WEIGHT), soft)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert gate(z_td(z)).get(keys.GATE_WEIGHT).eq(1).all()
    gate.hard = True
    assert gate(z_td(z)).get(keys.GATE_WEIGHT).eq(1).all()
    gate.hard = False
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(gate(z_td(z)).get(keys.GATE_WEIGHT), soft)


def test_inactive_agents_gate_closed_prob_kept():
    active = torch.tensor([[True, False, True]])
    td = constant_student(2.0)(z_td(torch.randn(1, 3, 4), active))
    assert td.get(keys.GATE).squeeze(-1).tolist() == [[1.0, 0.0, 1.0]]
    assert td.get(keys.GATE_WEIGHT)[0, 1].item() == 0.0
    assert td.get(keys.GATE_PROB)[0, 1].item() > 0.5


@pytest.mark.parametrize("mode", ["straight_through", "soft"])
def test_student_gate_gradients_flow_through_the_weight(mode, agent_td):
    parts = build_strategy("ucmar", top_k=4, radius=None, gate_mode=mode)
    td = parts.trunk(agent_td(batch=(2,), n=5))
    parts.head(td).get(keys.LOGITS).pow(2).sum().backward()
    grads = [p.grad for p in parts.gate.parameters()]
    assert all(g is not None and g.abs().sum() > 0 for g in grads)


def test_soft_mode_hard_gate_blocks_gate_gradients(agent_td):
    parts = build_strategy("ucmar", top_k=4, radius=None, gate_mode="soft")
    parts.gate.hard = True
    td = parts.trunk(agent_td(batch=(2,), n=5))
    parts.head(td).get(keys.LOGITS).pow(2).sum().backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in parts.gate.parameters())


def test_student_gate_depends_on_own_observation_only(agent_td):
    torch.manual_seed(0)
    parts = build_strategy("ucmar", top_k=4, radius=None)
    td = agent_td(batch=(1,), n=6, seed=3)
    first = parts.actor(td.clone())
    changed = td.clone()
    obs = changed.get(keys.OBSERVATION)
    obs[:, 1:] = 1 - obs[:, 1:]  # every agent but 0 sees something else
    second = parts.actor(changed)
    assert torch.equal(first.get(keys.GATE_PROB)[:, 0], second.get(keys.GATE_PROB)[:, 0])
    assert not torch.equal(first.get(keys.GATE_PROB)[:, 1:], second.get(keys.GATE_PROB)[:, 1:])
    # agent 0's message and logits did change: its neighbours' observations changed
    assert not torch.allclose(first.get(keys.MESSAGE)[:, 0], second.get(keys.MESSAGE)[:, 0])


def test_constant_gate_values_and_validation():
    td = ConstantGate(1)(z_td(torch.randn(2, 3, 4), torch.tensor([[True, True, False]] * 2)))
    assert td.get(keys.GATE).shape == (2, 3, 1)
    assert td.get(keys.GATE).squeeze(-1).tolist() == [[1.0, 1.0, 0.0]] * 2
    assert ConstantGate(0)(z_td(torch.randn(3, 4))).get(keys.GATE_WEIGHT).eq(0).all()
    with pytest.raises(ValueError, match="0.5"):
        ConstantGate(0.5)


def test_random_gate_samples_and_replays():
    gate = RandomGate(0.5)
    z = torch.randn(1, 400, 4)
    torch.manual_seed(0)
    collected = gate(z_td(z))
    sample = collected.get(keys.GATE).clone()
    assert 100 < sample.sum() < 300  # Bernoulli(0.5) over 400 agents
    assert torch.equal(collected.get(keys.GATE_WEIGHT), sample)
    assert collected.get(keys.GATE_PROB).eq(0.5).all()
    torch.manual_seed(1)
    # a policy input (step_mdp carries the previous step's gate over): a fresh draw
    assert not torch.equal(gate(collected.clone()).get(keys.GATE), sample)
    for seed in (2, 3):  # a stored transition: its own draw, whatever the random stream
        torch.manual_seed(seed)
        assert torch.equal(gate(as_transition(collected)).get(keys.GATE), sample)
    with pytest.raises(ValueError):
        RandomGate(1.5)


def test_stored_transition_without_a_gate_draws_one():
    td = RandomGate(1.0)(as_transition(z_td(torch.randn(3, 4))))
    assert td.get(keys.GATE).eq(1).all()


def set_ic3net(gate, weight, bias):
    with torch.no_grad():
        gate.logit.weight.copy_(torch.tensor([weight]))
        gate.logit.bias.fill_(bias)


def test_ic3net_gate_log_prob_and_replay_recomputes_with_current_params():
    gate = IC3NetGate(d=2)
    set_ic3net(gate, [1.0, 0.0], 0.0)
    z = torch.tensor([[[2.0, 0.0], [-1.0, 0.0], [0.0, 3.0]]])
    active = torch.tensor([[True, True, False]])
    torch.manual_seed(0)
    collected = gate(z_td(z, active))
    g = collected.get(keys.GATE)
    assert g[0, 2].item() == 0.0  # inactive: closed
    logits = torch.tensor([2.0, -1.0])
    expected = [
        math.log(1 / (1 + math.exp(-lg)))
        if g[0, i].item() == 1
        else math.log(1 / (1 + math.exp(lg)))
        for i, lg in enumerate(logits.tolist())
    ]
    lp = collected.get(keys.GATE_LOG_PROB)
    assert lp.shape == (1, 3)
    assert torch.allclose(lp[0, :2], torch.tensor(expected), atol=1e-6)
    assert lp[0, 2].item() == 0.0
    # new parameters, replayed: same gates, log-prob of the stored gates under the new logit
    set_ic3net(gate, [0.0, 0.0], 1.5)
    replayed = gate(as_transition(collected))
    assert torch.equal(replayed.get(keys.GATE), g)
    p_open = 1 / (1 + math.exp(-1.5))
    expected = [math.log(p_open) if g[0, i].item() == 1 else math.log(1 - p_open) for i in range(2)]
    assert torch.allclose(
        replayed.get(keys.GATE_LOG_PROB)[0, :2], torch.tensor(expected), atol=1e-6
    )
    replayed.get(keys.GATE_LOG_PROB).sum().backward()
    assert gate.logit.bias.grad is not None and gate.logit.bias.grad.abs() > 0


def test_ic3net_gate_mode_at_execution():
    gate = IC3NetGate(d=2)
    set_ic3net(gate, [1.0, 0.0], 0.0)
    z = torch.tensor([[0.5, 0.0], [-0.5, 0.0]])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = gate(z_td(z))
    assert td.get(keys.GATE).squeeze(-1).tolist() == [1.0, 0.0]
    assert torch.equal(td.get(keys.GATE_WEIGHT), td.get(keys.GATE))


def test_student_gate_loss_trains_the_gate_network_only_by_default():
    torch.manual_seed(0)
    encoder = torch.nn.Linear(4, 8)
    z = encoder(torch.randn(2, 3, 4))
    for detach, encoder_gets_grad in ((True, False), (False, True)):
        gate = StudentGate(8, hidden=8, detach_input=detach)
        encoder.zero_grad()
        td = gate(z_td(z))
        loss = torch.nn.functional.binary_cross_entropy(td.get(keys.GATE_PROB),
                                                        torch.ones(2, 3, 1))
        loss.backward(retain_graph=True)
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in gate.parameters())
        reached = encoder.weight.grad is not None and encoder.weight.grad.abs().sum() > 0
        assert reached == encoder_gets_grad
    assert StudentGate(8).detach_input is True


def test_hard_gates_switches_to_execution_inside_the_block_only():
    from ucmar.modules import hard_gates

    gate = StudentGate(4, hidden=4, mode="soft")
    z = torch.randn(2, 3, 4)
    with hard_gates(gate):
        td = gate(z_td(z))
        assert torch.equal(td.get(keys.GATE_WEIGHT), td.get(keys.GATE))
    assert gate.hard is None
    td = gate(z_td(z))  # training again: the soft probability multiplies the message
    assert torch.equal(td.get(keys.GATE_WEIGHT), td.get(keys.GATE_PROB))
    constant = ConstantGate(1.0)
    with hard_gates(constant), hard_gates(None):
        pass
    assert not hasattr(constant, "hard")


def test_straight_through_weight_is_the_hard_gate_in_training_and_execution():
    """The weight that multiplies Msg is exactly g = 1[g_hat > tau_g] (bitwise) whatever
    the phase: no exploration type, RANDOM (collection), DETERMINISTIC (inside any TorchRL
    loss, and evaluation), and hard_gates. The soft mode differs between the phases."""
    from ucmar.modules import hard_gates

    torch.manual_seed(0)
    z = torch.randn(6, 5, 4) * 3
    gate = StudentGate(d=4, hidden=4)
    assert gate.mode == "straight_through"
    reference = (gate.prob(z) > 0.5).float()
    assert 0 < reference.mean() < 1  # both open and closed gates occur
    weights = [gate(z_td(z)).get(keys.GATE_WEIGHT)]
    for kind in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(kind):
            weights.append(gate(z_td(z)).get(keys.GATE_WEIGHT))
    with hard_gates(gate):
        weights.append(gate(z_td(z)).get(keys.GATE_WEIGHT))
    for weight in weights:
        assert torch.equal(weight, reference)
    soft = StudentGate(d=4, hidden=4, mode="soft")
    soft.load_state_dict(gate.state_dict())
    with set_exploration_type(ExplorationType.RANDOM):
        collected = soft(z_td(z)).get(keys.GATE_WEIGHT)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        in_loss = soft(z_td(z)).get(keys.GATE_WEIGHT)
    assert not torch.equal(collected, in_loss)  # the old behaviour: g_hat vs g
    with pytest.raises(ValueError, match="'hard'.*straight_through.*soft"):
        StudentGate(4, mode="hard")


def test_straight_through_gradient_reaches_g_hat_by_hand():
    """L = sum(Fuse(z, w * m)) with W_m = W_o = I, no context: z + tanh(w m). At the open
    gate w = g = 1 the straight-through gradient is dL/dg_hat = dL/dw
    = sum_k m_k (1 - tanh(m_k)^2), and dL/db = dL/dg_hat * s (1 - s), s = sigmoid(b)."""
    from ucmar.modules import MessageFusion

    bias = 0.3
    gate = constant_student(bias)  # g_hat = sigmoid(0.3) = 0.574 > 0.5: open, w = 1
    fusion = MessageFusion(d=4, d_msg=4, context=False)
    with torch.no_grad():
        fusion.w_m.weight.copy_(torch.eye(4))
        fusion.w_o.weight.copy_(torch.eye(4))
    m = torch.tensor([[[0.2, 0.4, -0.5, 1.0]]])
    td = gate(z_td(torch.zeros(1, 1, 4)))
    g_hat = td.get(keys.GATE_PROB)
    g_hat.retain_grad()
    td.set(keys.MESSAGE, m)
    fusion(td).get(keys.Z_FUSE).sum().backward()
    d_g_hat = sum(mk * (1 - math.tanh(mk) ** 2) for mk in (0.2, 0.4, -0.5, 1.0))
    s = 1 / (1 + math.exp(-bias))
    assert d_g_hat == pytest.approx(0.192209 + 0.342256 - 0.393224 + 0.419974, abs=1e-5)
    assert g_hat.grad.item() == pytest.approx(d_g_hat, rel=1e-5)
    assert gate.net[-1].bias.grad.item() == pytest.approx(d_g_hat * s * (1 - s), rel=1e-5)


def test_student_gate_exploration_opens_closed_gates_in_training_and_replays():
    """explore=eps: collection opens a closed gate with probability eps (gate = max(g, e)),
    a stored transition replays its e, execution has e = 0; eps = 0 keeps the paper's keys."""
    gate = StudentGate(d=4, hidden=3, explore=0.25)
    with torch.no_grad():  # g_hat = sigmoid(-5) < 0.5: every student decision is closed
        gate.net[-1].weight.zero_()
        gate.net[-1].bias.fill_(-5.0)
    z = torch.randn(1, 2000, 4)
    torch.manual_seed(0)
    with set_exploration_type(ExplorationType.RANDOM):
        collected = gate(z_td(z))
    opened = collected.get(keys.GATE_EXPLORE)
    # Bernoulli(0.25) over 2000 agents: mean 0.25, sd sqrt(0.25 * 0.75 / 2000) = 0.0097
    assert abs(opened.mean().item() - 0.25) < 0.04
    assert torch.equal(collected.get(keys.GATE), opened)  # max(0, e) = e
    # the straight-through weight: value max(g, e), gradient through g_hat
    assert torch.equal(collected.get(keys.GATE_WEIGHT).detach(), opened)
    for seed in (1, 2):  # a stored transition: its own e, whatever the random stream or mode
        torch.manual_seed(seed)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            replay = gate(as_transition(collected))
        assert torch.equal(replay.get(keys.GATE), opened)
    with set_exploration_type(ExplorationType.DETERMINISTIC):  # execution: the hard gate only
        executed = gate(z_td(z))
    assert executed.get(keys.GATE).eq(0).all() and executed.get(keys.GATE_EXPLORE).eq(0).all()
    with torch.no_grad():  # an open student gate stays open, explored or not
        gate.net[-1].bias.fill_(5.0)
    with set_exploration_type(ExplorationType.RANDOM):
        assert gate(z_td(z)).get(keys.GATE).eq(1).all()
    paper = StudentGate(d=4, hidden=3)
    assert keys.GATE_EXPLORE not in paper.out_keys and len(paper.in_keys) == 2
    with pytest.raises(ValueError, match="explore"):
        StudentGate(d=4, explore=1.5)


def test_sampled_student_gate_draws_at_its_probability_and_replays():
    """mode="sampled": g ~ Bernoulli(g_hat) in collection and execution alike, a stored
    transition gets its own draw back, and the weight is g with a straight-through gradient."""
    from ucmar.modules import hard_gates

    bias = math.log(0.3 / 0.7)  # g_hat = sigmoid(bias) = 0.3, below tau_g: a threshold closes
    gate = constant_student(bias, mode="sampled")
    z = torch.randn(1, 4000, 4)
    rates = []
    for kind in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        torch.manual_seed(0)
        with set_exploration_type(kind):
            out = gate(z_td(z))
        assert out.get(keys.GATE_PROB).detach().sub(0.3).abs().max() < 1e-6
        rates.append(out.get(keys.GATE).mean().item())
    # Bernoulli(0.3) over 4000 agents: sd sqrt(0.3 * 0.7 / 4000) = 0.0072, in both phases
    assert all(abs(rate - 0.3) < 0.03 for rate in rates)
    with hard_gates(gate), set_exploration_type(ExplorationType.DETERMINISTIC):
        assert abs(gate(z_td(z)).get(keys.GATE).mean().item() - 0.3) < 0.03  # hard: no change
    torch.manual_seed(1)
    with set_exploration_type(ExplorationType.RANDOM):
        collected = gate(z_td(z))
    drawn = collected.get(keys.GATE)
    assert torch.equal(collected.get(keys.GATE_WEIGHT).detach(), drawn)
    for seed in (2, 3):  # a stored transition: the same draw whatever the random stream
        torch.manual_seed(seed)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            assert torch.equal(gate(as_transition(collected)).get(keys.GATE), drawn)
    # the straight-through gradient: d sum(w) / d bias = sum over agents of s (1 - s)
    replay = gate(as_transition(collected))
    replay.get(keys.GATE_WEIGHT).sum().backward()
    assert gate.net[-1].bias.grad.item() == pytest.approx(4000 * 0.3 * 0.7, rel=1e-4)
    assert len(gate.in_keys) == 3  # the transition marker is read for the replay


def test_execution_threshold_applies_inside_hard_gates_only():
    """tau_exec: g_hat = 0.45 is closed at the training threshold 0.5 (collection, the loss)
    and open at the execution threshold 0.4 (inside hard_gates: evaluation, exports)."""
    from ucmar.modules import hard_gates

    gate = StudentGate(d=4, hidden=3, threshold=0.5, execution_threshold=0.4)
    with torch.no_grad():
        gate.net[-1].weight.zero_()
        gate.net[-1].bias.fill_(math.log(0.45 / 0.55))
    z = torch.randn(1, 5, 4)
    for kind in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(kind):
            assert gate(z_td(z)).get(keys.GATE).eq(0).all()
    with hard_gates(gate):
        assert gate.threshold == 0.4
        assert gate(z_td(z)).get(keys.GATE).eq(1).all()
    assert gate.threshold == 0.5 and gate.hard is None  # restored
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert gate(z_td(z)).get(keys.GATE).eq(0).all()
    # without one, execution repeats training
    plain = constant_student(math.log(0.45 / 0.55))
    with hard_gates(plain):
        assert plain.threshold == 0.5 and plain(z_td(z)).get(keys.GATE).eq(0).all()
    with pytest.raises(ValueError, match="execution_threshold"):
        StudentGate(d=4, execution_threshold=1.5)
