"""Metric definitions on hand-made rollouts."""

import math

import pytest
import torch
from tensordict import TensorDict

from ucmar.metrics import episode_metrics, mean_and_interval, paired_difference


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
