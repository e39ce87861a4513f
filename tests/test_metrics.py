"""Metric definitions on hand-made rollouts."""

import math

import pytest
import torch
from tensordict import TensorDict

from ucmar.losses import TeacherGateLoss
from ucmar.metrics import (
    episode_metrics,
    gate_precision_recall,
    mean_and_interval,
    message_statistics,
    paired_difference,
)

LN2 = math.log(2)


def rollout(gate, active, done, neighbour_mask=None):
    """A (1, T) rollout of N agents with the given per-step gate/active and team done."""
    t, n = gate.shape
    agents = {"gate": gate[None, :, :, None].float(), "active": active[None]}
    if neighbour_mask is not None:
        agents["neighbour_mask"] = neighbour_mask[None]
    end = {"arrived": torch.zeros(1, t, n, dtype=torch.bool),
           "arrival_step": torch.zeros(1, t, n, dtype=torch.long),
           "collisions": torch.zeros(1, t, n, dtype=torch.long),
           "obstacle_bumps": torch.zeros(1, t, n, dtype=torch.long)}
    return TensorDict({
        "agents": agents,
        "next": {"done": done[None, :, None], "step_count": torch.arange(1, t + 1)[None, :, None],
                 "agents": end},
    }, batch_size=[1, t])


def test_gate_rate_and_messages_count_active_agent_steps_only():
    gate = torch.tensor([[1, 0, 1], [1, 1, 0]])
    active = torch.tensor([[True, True, False], [True, True, False]])
    mask = torch.tensor([[[True, True], [True, False], [False, False]],
                         [[True, False], [False, False], [False, False]]])
    m = episode_metrics(rollout(gate, active, torch.tensor([False, True]), mask))
    # active agent-steps: 4; open gates among them: 1 + 0 + 1 + 1 = 3
    assert m["gate_rate"].tolist() == [0.75]
    # messages g_i |N_i|: 1*2 + 0*1 + 1*1 + 1*0 = 3 over 4 active agent-steps
    assert m["messages_per_agent_step"].tolist() == [0.75]


def test_messages_without_a_selector_reach_every_other_active_agent():
    gate = torch.tensor([[1, 0, 1]])
    active = torch.tensor([[True, True, False]])
    m = episode_metrics(rollout(gate, active, torch.tensor([True])))
    # 2 active agents: each would reach 1 other; only agent 0's gate is open -> 1 / 2
    assert m["messages_per_agent_step"].tolist() == [0.5]


def test_two_episodes_in_one_row_are_measured_separately():
    gate = torch.tensor([[1], [1], [0], [0]])
    active = torch.ones(4, 1, dtype=torch.bool)
    m = episode_metrics(rollout(gate, active, torch.tensor([False, True, False, True])))
    assert m["gate_rate"].tolist() == [1.0, 0.0]


def test_interval_is_student_t_and_clipped_to_bounds():
    mean, low, high = mean_and_interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)  # t_{0.975, 2} * s / sqrt(n)
    assert (mean, low, high) == pytest.approx((2.0, 2.0 - half, 2.0 + half))
    assert mean_and_interval([0.9, 1.0, 1.0], bounds=(0.0, 1.0))[2] == 1.0
    assert mean_and_interval([0.5]) == (0.5, 0.5, 0.5)


def test_paired_difference_hand_cases():
    # differences 1, 2, 3: mean 2, sd 1, t_{0.975, 2} = 4.3027: half-width 4.3027 / sqrt(3)
    mean, low, high, verdict = paired_difference([2.0, 4.0, 6.0], [1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0)
    assert (low, high) == pytest.approx((2.0 - 2.4841, 2.0 + 2.4841), abs=1e-4)
    assert verdict == "no"
    # differences 0.9, 1.0, 1.1: sd 0.1, half-width 0.2484: excludes 0
    assert paired_difference([1.9, 2.0, 2.1], [1.0, 1.0, 1.0])[3] == "yes"
    assert paired_difference([0.0, 0.0, 0.1], [1.0, 1.0, 1.0])[3] == "yes"  # below 0
    assert paired_difference([1.0], [0.5])[3] == "n/a"  # one pair: no interval
    assert paired_difference([1.0, 2.0], [0.5, 1.5])[3] == "n/a"  # no spread
    with pytest.raises(ValueError):
        paired_difference([1.0, 2.0], [1.0])


def test_the_seed_and_map_bootstrap_covers_both_levels():
    from ucmar.metrics import seed_map_bootstrap

    # identical values everywhere: a zero-width interval at that value
    assert seed_map_bootstrap([[0.5] * 8, [0.5] * 8]) == (0.5, 0.5, 0.5)
    # the mean is the mean of the seeds' means, not of the pooled values
    mean, low, high = seed_map_bootstrap([[1.0, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    assert mean == 0.5 and low == 0.0 and high == 1.0  # two seeds that disagree fully
    # seeds that agree on their mean but vary across maps: the interval reflects the maps
    wide = seed_map_bootstrap([[0.0, 1.0] * 16] * 3, resamples=2000)
    assert wide[0] == 0.5 and 0.3 < wide[1] < 0.45 and 0.55 < wide[2] < 0.7
    assert all(math.isnan(v) for v in seed_map_bootstrap([]))  # no data


# --- the message diagnostics (moved here from ucmar.losses.teacher)

def test_gate_precision_recall_by_hand():
    gate = torch.tensor([1.0, 1.0, 0.0, 1.0, 0.0, 1.0])
    target = torch.tensor([1.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    mask = torch.tensor([True, True, True, True, True, False])
    # open among the masked: 0, 1, 3; wanted: 0, 2, 3; both: 0, 3
    precision, recall = gate_precision_recall(gate, target, mask)
    assert precision == pytest.approx(2 / 3) and recall == pytest.approx(2 / 3)
    precision, recall = gate_precision_recall(torch.zeros(3), torch.zeros(3))
    assert math.isnan(precision) and math.isnan(recall)


def message_td():
    """Five agents, two actions, logits = z (d = 2) and Fuse(z, m) = z + m:
    a: z (1, 1) uniform, m (1, 0): z_full (2, 1), p = sigmoid(1); rel 1/sqrt2
    b: z (2, 0), m (-2, 0): z_full uniform; rel 1
    c: z (0, 3), m 0: nothing changes
    d: no neighbour (excluded from the message statistics); e: inactive."""
    z = torch.tensor([[[1.0, 1.0], [2.0, 0.0], [0.0, 3.0], [1.0, 0.0], [4.0, 0.0]]])
    m = torch.tensor([[[1.0, 0.0], [-2.0, 0.0], [0.0, 0.0], [5.0, 5.0], [1.0, 1.0]]])
    agents = TensorDict({
        "z_obs": z, "message": m,
        "neighbour_mask": torch.tensor([[[True], [True], [True], [False], [True]]]),
        "active": torch.tensor([[True, True, True, True, False]]),
        "gate": torch.tensor([[[1.0], [1.0], [0.0], [1.0], [0.0]]]),
    }, [1, 5])
    return TensorDict({"agents": agents}, [1])


def test_message_statistics_by_hand():
    def h(p):
        return -(p * math.log(p) + (1 - p) * math.log(1 - p))

    s1, s2 = 1 / (1 + math.exp(-1)), 1 / (1 + math.exp(-2))
    dh_a, dh_b = LN2 - h(s1), h(s2) - LN2  # 0.1109, -0.3278
    kl_a = LN2 - h(s1)  # KL(p || uniform) = ln 2 - H(p) for two actions
    kl_b = 0.5 * (math.log(0.5 / s2) + math.log(0.5 / (1 - s2)))  # KL(uniform || p_obs)
    teacher = TeacherGateLoss(lambda z: z, lambda z, m: z + m, eps=0.05, percentile=None)
    out = message_statistics(message_td(), lambda z: z, lambda z, m: z + m, eps=0.05,
                             teacher=teacher)
    assert out["message_rel_change"] == pytest.approx(1 / math.sqrt(2), rel=1e-5)  # of 0, .71, 1
    assert out["message_kl"] == pytest.approx((kl_a + kl_b + 0.0) / 3, rel=1e-5)
    # dH sorted (dh_b, 0, dh_a); linear interpolation at positions 0.2, 1, 1.8
    assert out["dh_q10"] == pytest.approx(dh_b * 0.8, abs=1e-6)
    assert out["dh_q50"] == pytest.approx(0.0, abs=1e-6)
    assert out["dh_q90"] == pytest.approx(dh_a * 0.8, abs=1e-6)
    assert out["dh_above_eps"] == pytest.approx(1 / 3)
    # targets y = 1[dH > 0.05]: a only (d has no neighbour); open among active: a, b, d
    assert out["gate_precision"] == pytest.approx(1 / 3) and out["gate_recall"] == 1.0
    no_teacher = message_statistics(message_td(), lambda z: z, lambda z, m: z + m)
    assert "gate_precision" not in no_teacher
    assert no_teacher["dh_above_eps"] == pytest.approx(1 / 3)  # dH > 0: a only
