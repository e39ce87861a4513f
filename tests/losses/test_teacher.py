import math

import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.config import TeacherConfig
from ucmar.losses import (
    TeacherGateLoss,
    communication_cost,
    entropy_reduction,
    gate_loss,
    gate_targets,
    message_kl,
    policy_gain,
    top2_entropy,
)
from ucmar.strategies import build_strategy

LN2 = 0.6931471805599453


def logits_of(probs):
    return torch.tensor(probs).log()  # zero probabilities become -inf logits


def test_top2_entropy_hand_cases():
    # a top-two tie: ln 2
    assert top2_entropy(logits_of([0.4, 0.4, 0.2, 0.0, 0.0])).item() == pytest.approx(LN2, abs=1e-6)
    # one-hot: 0
    assert top2_entropy(logits_of([1.0, 0.0, 0.0, 0.0, 0.0])).item() == 0.0
    # (0.6, 0.2, 0.2, 0, 0) -> (0.75, 0.25): -(0.75 ln 0.75 + 0.25 ln 0.25) = 0.562335144
    assert top2_entropy(logits_of([0.6, 0.2, 0.2, 0.0, 0.0])).item() == pytest.approx(
        0.562335144, abs=1e-6
    )
    # (0.5, 0.3, 0.2) -> (0.625, 0.375): 0.625 * 0.470003629 + 0.375 * 0.980829253 = 0.661563238
    assert top2_entropy(logits_of([0.2, 0.5, 0.3])).item() == pytest.approx(0.661563238, abs=1e-6)


def test_top2_entropy_batched_shift_invariant_and_finite_gradient():
    logits = torch.tensor([[[2.0, 2.0, 0.0], [5.0, -5.0, -5.0]]])
    h = top2_entropy(logits)
    assert h.shape == (1, 2)
    assert torch.allclose(top2_entropy(logits + 7.0), h)
    onehot = logits_of([1.0, 0.0, 0.0]).clone().requires_grad_(True)
    top2_entropy(onehot).backward()
    assert not torch.isnan(onehot.grad).any()


def test_entropy_reduction_positive_when_message_sharpens():
    near_tie = torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0])
    sharpened = near_tie + torch.tensor([2.0, 0.0, 0.0, 0.0, 0.0])
    assert entropy_reduction(near_tie, sharpened).item() > 0.3  # ln 2 - 0.365 = 0.328
    assert entropy_reduction(sharpened, near_tie).item() < -0.3
    assert entropy_reduction(near_tie, near_tie).item() == 0.0


def test_binary_soft_and_no_neighbour_targets():
    dh = torch.tensor([[0.1], [-0.2], [0.05], [0.3]])
    has = torch.tensor([[True], [True], [True], [False]])
    assert gate_targets(dh, has).squeeze(-1).tolist() == [1.0, 0.0, 1.0, 0.0]
    assert gate_targets(dh, has, eps=0.07).squeeze(-1).tolist() == [1.0, 0.0, 0.0, 0.0]
    soft = gate_targets(dh, has, target="soft", eta=0.1).squeeze(-1)
    # sigmoid(1) = 0.731058579, sigmoid(-2) = 0.119202922, sigmoid(0.5) = 0.622459331
    assert torch.allclose(soft, torch.tensor([0.731058579, 0.119202922, 0.622459331, 0.0]))


def test_percentile_target_over_valid_agents():
    dh = torch.tensor([0.1, 0.2, 0.3, 0.4, 9.0])
    valid = torch.tensor([True, True, True, True, False])
    # median of (0.1, 0.2, 0.3, 0.4) with linear interpolation = 0.25; the invalid 9.0 is ignored
    y = gate_targets(dh, None, percentile=50, mask=valid)
    assert y.tolist() == [0.0, 0.0, 1.0, 1.0, 1.0]


def test_magnitude_target_counts_a_message_that_moves_the_entropy_either_way():
    dh = torch.tensor([0.3, -0.5, 0.05, -0.02, 0.0, -0.9])
    has = torch.tensor([True, True, True, True, True, False])
    # |dH| > 0.1: 0.3 and -0.5; the last agent has no neighbour, so 0 whatever its dH
    y = gate_targets(dh, has, target="magnitude", eps=0.1)
    assert y.tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    # percentile over the valid |dH| = (0.3, 0.5, 0.05, 0.02, 0.0): the median is 0.05
    y = gate_targets(dh, has, target="magnitude", percentile=50)
    assert y.tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    # 25th percentile of (0, 0.02, 0.05, 0.3, 0.5) = 0.02 (position 1): 0.05 is now above
    y = gate_targets(dh, has, target="magnitude", percentile=25)
    assert y.tolist() == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    # the binary target at the same percentile of dH itself (-0.5, -0.02, 0, 0.05, 0.3):
    # 25th = -0.02, so only the positive side and 0 pass, never -0.5
    y = gate_targets(dh, has, target="binary", percentile=25)
    assert y.tolist() == [1.0, 0.0, 1.0, 0.0, 1.0, 0.0]


def test_action_flip_target():
    logits_obs = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    logits_full = torch.tensor([[0.0, 1.0], [2.0, 0.0], [0.0, 1.0]])
    y = gate_targets(
        torch.zeros(3, 1),
        torch.tensor([[True], [True], [False]]),
        target="action_flip",
        logits_obs=logits_obs,
        logits_full=logits_full,
    )
    assert y.squeeze(-1).tolist() == [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="target"):
        gate_targets(torch.zeros(3), target="entropy")


def test_policy_gain_by_hand():
    # three actions; pi_obs = (0.5, 0.25, 0.25), pi_full = (0.2, 0.6, 0.2)
    logits_obs = logits_of([[0.5, 0.25, 0.25]] * 3)
    logits_full = logits_of([[0.2, 0.6, 0.2]] * 3)
    # agent 0: gate closed (pi_old = pi_obs), took action 1, A = 2: (0.6 - 0.25) / 0.25 * 2
    # agent 1: gate open (pi_old = pi_full), took action 0, A = -1: (0.2 - 0.5) / 0.2 * -1
    # agent 2: gate closed, took action 2, A = 0.5: (0.2 - 0.25) / 0.25 * 0.5
    action = torch.tensor([1, 0, 2])
    old = torch.tensor([0.25, 0.2, 0.25]).log()
    advantage = torch.tensor([[2.0], [-1.0], [0.5]])
    gain = policy_gain(logits_obs, logits_full, action, old, advantage)
    assert gain.shape == (3, 1)
    assert gain.squeeze(-1).tolist() == pytest.approx([2.8, 1.5, -0.1], abs=1e-6)


def test_policy_gain_expectation_is_the_policy_improvement_whatever_the_baseline():
    # E_{a ~ pi_old}[gain] = sum_a (pi_full(a) - pi_obs(a)) A(a): with A = (1, 3, -2),
    # (0.2 - 0.5) * 1 + (0.6 - 0.25) * 3 + (0.2 - 0.25) * -2 = -0.3 + 1.05 + 0.1 = 0.85
    p_old = torch.tensor([0.3, 0.3, 0.4])
    for baseline in (0.0, 5.0, -7.0):
        advantage = torch.tensor([1.0, 3.0, -2.0]) + baseline
        gain = policy_gain(logits_of([[0.5, 0.25, 0.25]] * 3), logits_of([[0.2, 0.6, 0.2]] * 3),
                           torch.arange(3), p_old.log(), advantage.unsqueeze(-1))
        assert float((p_old * gain.squeeze(-1)).sum()) == pytest.approx(0.85, abs=1e-5)


def test_advantage_target_thresholds_the_gain():
    dh = torch.tensor([0.3, -0.5, 0.05, -0.02, 0.0])  # ignored by this target
    gain = torch.tensor([-0.4, 0.9, 0.0, 0.2, 1.5])
    has = torch.tensor([True, True, True, True, False])
    y = gate_targets(dh, has, target="advantage", gain=gain)
    assert y.tolist() == [0.0, 1.0, 0.0, 1.0, 0.0]  # gain > 0; the last has no neighbour
    # median of the valid gains (-0.4, 0, 0.2, 0.9) = 0.1: 0.9 and 0.2 pass
    y = gate_targets(dh, has, target="advantage", gain=gain, percentile=50)
    assert y.tolist() == [0.0, 1.0, 0.0, 1.0, 0.0]
    # 75th percentile = 0.2 + 0.25 * 0.7 = 0.375: only 0.9
    y = gate_targets(dh, has, target="advantage", gain=gain, percentile=75)
    assert y.tolist() == [0.0, 1.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="gain"):
        gate_targets(dh, has, target="advantage")


def test_teacher_advantage_target_reads_the_rollout():
    # hand_td: head = identity, Fuse = z + m; agent 0: z_obs (1, 1, 0, 0, 0), z_full
    # (3, 1, 0, 0, 0); it took action 0 with the fused policy (gate open) and A = 1.5
    td = hand_td()
    pi_obs = torch.softmax(torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0]), 0)
    pi_full = torch.softmax(torch.tensor([3.0, 1.0, 0.0, 0.0, 0.0]), 0)
    td.set(keys.ACTION, torch.tensor([[0, 0, 0]]))
    td.set(keys.SAMPLE_LOG_PROB, torch.tensor([[float(pi_full[0].log()), -1.0, -1.0]]))
    td.set(keys.ADVANTAGE, torch.tensor([[[1.5], [2.0], [3.0]]]))
    teacher = TeacherGateLoss(lambda z: z, lambda z, m: z + m, target="advantage",
                              percentile=None)  # 1[gain > 0]
    assert teacher.needs_advantage and not TeacherGateLoss(lambda z: z, lambda z, m: z).needs_advantage
    teacher.compute_targets(td)
    gain0 = float((pi_full[0] - pi_obs[0]) / pi_full[0] * 1.5)  # > 0: the message helped
    assert gain0 > 0
    # agent 1 has no neighbour (target 0; its message is 0, so its gain is 0 too)
    assert td.get(keys.GATE_TARGET)[0, :2, 0].tolist() == [1.0, 0.0]
    # the same step with a negative advantage: acting on the message is now the mistake
    td.set(keys.ADVANTAGE, torch.tensor([[[-1.5], [2.0], [3.0]]]))
    teacher.compute_targets(td)
    assert td.get(keys.GATE_TARGET)[0, 0, 0].item() == 0.0


def test_gate_loss_hand_cases():
    g = torch.tensor([0.8, 0.3])
    y = torch.tensor([1.0, 0.0])
    # -ln 0.8 = 0.223143551, -ln 0.7 = 0.356674944
    assert gate_loss(g, y).item() == pytest.approx((0.223143551 + 0.356674944) / 2, abs=1e-6)
    assert gate_loss(g, y, mask=torch.tensor([True, False])).item() == pytest.approx(
        0.223143551, abs=1e-6
    )
    # MSE: (0.2^2 + 0.3^2) / 2 = 0.065
    assert gate_loss(g, y, kind="mse").item() == pytest.approx(0.065, abs=1e-6)
    # class balanced: 1 positive, 3 negatives among 4 -> weights 4/2 = 2 and 4/6
    g = torch.tensor([0.5, 0.1, 0.1, 0.1])
    y = torch.tensor([1.0, 0.0, 0.0, 0.0])
    expected = (2 * LN2 + (4 / 6) * 3 * 0.105360516) / 4
    assert gate_loss(g, y, class_balanced=True).item() == pytest.approx(expected, abs=1e-6)


def test_communication_cost_is_masked_mean():
    g = torch.tensor([[0.2], [0.4], [1.0]])
    assert communication_cost(g).item() == pytest.approx(1.6 / 3)
    assert communication_cost(g, torch.tensor([[True], [True], [False]])).item() == pytest.approx(
        0.3
    )


def hand_td():
    # head = identity on 5-dim z, Fuse(z, m) = z + m
    z_obs = torch.tensor([[[1.0, 1.0, 0.0, 0.0, 0.0], [3.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 5]])
    message = torch.tensor([[[2.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 5, [0.0, 4.0, 0.0, 0.0, 0.0]]])
    fields = {
        "z_obs": z_obs,
        "message": message,
        "neighbour_mask": torch.tensor([[[True, False], [False, False], [True, True]]]),
        "gate_prob": torch.tensor([[[0.8], [0.4], [0.9]]]),
        "active": torch.tensor([[True, True, False]]),
    }
    return TensorDict({"agents": TensorDict(fields, [1, 3])}, [1])


def test_teacher_gate_loss_hand_case():
    # the paper's Eq. 29: 1[dH > 0], plain BCE
    teacher = TeacherGateLoss(lambda z: z, lambda z, m: z + m, percentile=None,
                              class_balanced=False)
    td = hand_td()
    out = teacher(td)
    # agent 0: H2 from a tie (ln 2) to a top-2 logit gap of 2: p = sigmoid(2)
    p = 1 / (1 + math.exp(-2))
    h_full = -(p * math.log(p) + (1 - p) * math.log(1 - p))
    dh = td.get(keys.ENTROPY_REDUCTION)
    assert dh[0, 0, 0].item() == pytest.approx(LN2 - h_full, abs=1e-6)
    # agent 1 has no neighbour: target 0; agent 2 is inactive: left out of the means
    assert td.get(keys.GATE_TARGET)[0, :2, 0].tolist() == [1.0, 0.0]
    assert out["loss_gate"].item() == pytest.approx((-math.log(0.8) - math.log(0.6)) / 2, abs=1e-6)
    assert out["loss_comm"].item() == pytest.approx(0.6, abs=1e-6)
    assert out["entropy_reduction"].item() == pytest.approx(LN2 - h_full, abs=1e-6)
    assert out["gate_target"].item() == pytest.approx(0.5)
    assert td.get(keys.LOGITS_OBS).shape == td.get(keys.LOGITS_FULL).shape == (1, 3, 5)
    # an extra mask drops agent 0
    out = teacher(hand_td(), mask=torch.tensor([[False, True, True]]))
    assert out["loss_gate"].item() == pytest.approx(-math.log(0.6), abs=1e-6)


def test_teacher_defaults_are_the_experiments():
    teacher = TeacherGateLoss(lambda z: z, lambda z, m: z)
    settings = TeacherConfig()
    assert (teacher.target, teacher.eps, teacher.eta, teacher.percentile,
            teacher.class_balanced) == (settings.target, settings.eps, settings.eta,
                                        settings.percentile, settings.class_balanced)


def test_teacher_options_validated_and_binary_only_options_unused_elsewhere():
    with pytest.raises(ValueError, match="percentile"):
        TeacherGateLoss(lambda z: z, lambda z, m: z, percentile=150)
    # the experiment default (percentile, class balancing) must not block another target
    soft = TeacherGateLoss(lambda z: z, lambda z, m: z, target="soft", percentile=75,
                           class_balanced=True)
    assert soft.percentile is None and soft.class_balanced is False
    flip = TeacherGateLoss(lambda z: z, lambda z, m: z, target="action_flip", percentile=75,
                           class_balanced=True)
    assert flip.percentile is None and flip.class_balanced is True
    magnitude = TeacherGateLoss(lambda z: z, lambda z, m: z, target="magnitude", percentile=75,
                                class_balanced=True)
    assert magnitude.percentile == 75 and magnitude.class_balanced is True


def test_teacher_on_the_ucmar_actor_trains_only_the_gate():
    torch.manual_seed(0)
    parts = build_strategy("ucmar", d=16, message_dim=8, conv_channels=4, radius=2.0, top_k=2)
    obs = (torch.rand(2, 6, 3, 11, 11) > 0.7).float()
    positions = torch.tensor([[[0, 0], [0, 1], [0, 2], [5, 5], [9, 9], [9, 10]]] * 2)
    agents = TensorDict(
        {"observation": obs, "position": positions, "active": torch.ones(2, 6, dtype=torch.bool)},
        [2, 6],
    )
    td = parts.actor(TensorDict({"agents": agents}, [2]))
    teacher = TeacherGateLoss(parts.head, parts.fusion, target="soft")
    out = teacher(td)
    assert list(teacher.parameters()) == []  # the head and fusion stay the actor's
    y = td.get(keys.GATE_TARGET)
    assert y[:, 3].eq(0).all()  # agent 3 (5, 5) has nobody within 2 cells
    assert torch.isfinite(out["loss_gate"])
    # the logits the teacher used are head(z_obs) and head(Fuse(z_obs, Msg))
    z = td.get(keys.Z_OBS)
    assert torch.allclose(td.get(keys.LOGITS_OBS), parts.head.logits(z))
    assert torch.allclose(
        td.get(keys.LOGITS_FULL), parts.head.logits(parts.fusion.fuse(z, td.get(keys.MESSAGE)))
    )
    (out["loss_gate"] + out["loss_comm"]).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in parts.gate.parameters())
    assert all(p.grad is None for p in parts.head.parameters())
    assert all(p.grad is None for p in parts.fusion.parameters())


def test_kl_target_counts_any_move_of_the_action_distribution():
    # two actions. a: pi_obs = pi_full = (0.5, 0.5), KL 0. b: the top action swaps,
    # (0.8, 0.2) -> (0.2, 0.8): dH = 0 (the same entropy), KL = 0.2 ln(0.2/0.8) + 0.8 ln(0.8/0.2)
    # = 0.6 ln 4 = 0.831777. c: (0.5, 0.5) -> (0.6, 0.4): KL = 0.6 ln 1.2 + 0.4 ln 0.8 = 0.020136
    logits_obs = logits_of([[0.5, 0.5], [0.8, 0.2], [0.5, 0.5]])
    logits_full = logits_of([[0.5, 0.5], [0.2, 0.8], [0.6, 0.4]])
    kl = message_kl(logits_obs, logits_full)
    assert kl.tolist() == pytest.approx([0.0, 0.831777, 0.020136], abs=1e-5)
    dh = entropy_reduction(logits_obs, logits_full).unsqueeze(-1)
    assert dh[1].item() == pytest.approx(0.0, abs=1e-6)  # the entropy targets miss the swap
    y = gate_targets(dh, None, target="kl", eps=0.01, logits_obs=logits_obs,
                     logits_full=logits_full)
    assert y.squeeze(-1).tolist() == [0.0, 1.0, 1.0]
    # median of (0, 0.0201, 0.8318) = 0.0201: only the swap is above it
    y = gate_targets(dh, None, target="kl", percentile=50, logits_obs=logits_obs,
                     logits_full=logits_full)
    assert y.squeeze(-1).tolist() == [0.0, 1.0, 0.0]
    with pytest.raises(ValueError, match="logits"):
        gate_targets(dh, None, target="kl")
