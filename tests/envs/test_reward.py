"""The reward, by hand: potential-based shaping gamma * Phi(s') - Phi(s) with
Phi = -shaping * d (d the shortest-path distance to the goal), and the shared team reward."""

import pytest
import torch
from test_env import LEFT, RIGHT, WAIT, scripted

from ucmar import keys
from ucmar.config import ConfigError, ExperimentConfig, to_dataclass, validate
from ucmar.envs import make_env


def rewards(env, actions):
    return scripted(env, actions).get(("next", *keys.REWARD))[..., 0]


def test_potential_shaping_by_hand():
    # a..A: the goal is 3 cells away. shaping 0.5, gamma 0.9, step cost 0.1:
    # right (d 3 -> 2): 0.5 * (3 - 0.9 * 2) - 0.1 = 0.5
    # left  (d 2 -> 3): 0.5 * (2 - 0.9 * 3) - 0.1 = -0.45
    # wait  (d 3 -> 3): 0.5 * (3 - 0.9 * 3) - 0.1 = 0.05
    env = make_env("file", num_agents=1, map_str="a..A", max_steps=5,
                   reward={"shaping": 0.5, "step_cost": 0.1, "gamma": 0.9})
    r = rewards(env, [[RIGHT], [LEFT], [WAIT]])[:, 0]
    assert r.tolist() == pytest.approx([0.5, -0.45, 0.05])


def test_arrival_adds_the_goal_reward_and_the_last_potential_step():
    # aA: d 1 -> 0 = Phi 0 on the goal: goal 1 + 0.5 * (1 - 0.9 * 0) = 1.5
    env = make_env("file", num_agents=1, map_str="aA", max_steps=5,
                   reward={"shaping": 0.5, "gamma": 0.9})
    assert rewards(env, [[RIGHT]])[:, 0].tolist() == pytest.approx([1.5])


def test_discounted_shaping_telescopes_whatever_the_path():
    # sum_t gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0) = c * (d_0 - gamma^T d_T): two
    # different 4-step walks from d_0 = 4 to d_T = 2 give the same discounted shaping
    c, gamma = 0.3, 0.8
    walks = ([[RIGHT], [RIGHT], [WAIT], [WAIT]], [[LEFT], [RIGHT], [RIGHT], [RIGHT]])
    expected = c * (4 - gamma**4 * 2)  # 0.3 * (4 - 0.8192) = 0.95424
    for walk in walks:
        env = make_env("file", num_agents=1, map_str=".a...A", max_steps=10,
                       reward={"shaping": c, "gamma": gamma, "goal": 0.0})
        r = rewards(env, walk)[:, 0].double()
        discount = gamma ** torch.arange(len(r), dtype=torch.float64)
        assert (discount * r).sum().item() == pytest.approx(expected, abs=1e-6)


def test_gamma_one_is_the_old_plain_progress():
    env = make_env("file", num_agents=1, map_str="a..A", max_steps=5,
                   reward={"shaping": 0.5, "gamma": 1.0})
    assert rewards(env, [[RIGHT], [LEFT], [WAIT]])[:, 0].tolist() == pytest.approx(
        [0.5, -0.5, 0.0])


def test_config_shapes_undiscounted_unless_null_asks_for_the_learners_gamma():
    assert to_dataclass(ExperimentConfig()).env.reward.gamma == 1.0  # the default
    cfg = to_dataclass({"algo": {"gamma": 0.9}, "env": {"reward": {"gamma": None}}})
    assert cfg.env.reward.gamma == 0.9  # null: algo.gamma
    cfg = to_dataclass({"algo": {"gamma": 0.9}, "env": {"reward": {"gamma": 0.5}}})
    assert cfg.env.reward.gamma == 0.5


def test_team_reward_is_the_same_mean_for_every_agent():
    # a.A (agent 0: goal 2 cells right), b..B (agent 1: goal 3 cells right); shaping 0.5,
    # gamma 0.9, step cost 0.1. Agent 0 steps right (d 2 -> 1): 0.5 * (2 - 0.9) - 0.1 = 0.45;
    # agent 1 waits (d 3 -> 3): 0.5 * (3 - 2.7) - 0.1 = 0.05. Individual: (0.45, 0.05);
    # team: both get (0.45 + 0.05) / 2 = 0.25. Next step agent 0 arrives: 1 + 0.5 * 1 - 0.1
    # = 1.4 and agent 1 steps left into the border (d 3 -> 3): 0.05; team (1.4 + 0.05) / 2.
    kwargs = dict(num_agents=2, map_str="a.A.\nb..B", max_steps=5)
    reward = {"shaping": 0.5, "gamma": 0.9, "step_cost": 0.1}
    own = rewards(make_env("file", **kwargs, reward=reward), [[RIGHT, WAIT], [RIGHT, LEFT]])
    assert own.tolist() == [pytest.approx([0.45, 0.05]), pytest.approx([1.4, 0.05])]
    team = rewards(make_env("file", **kwargs, reward={**reward, "team": True}),
                   [[RIGHT, WAIT], [RIGHT, LEFT]])
    assert team.tolist() == [pytest.approx([0.25, 0.25]), pytest.approx([0.725, 0.725])]


def test_neighbour_weight_adds_the_mean_reward_of_the_agents_in_view():
    # row 0 "a.A..cC", row 1 "b..B...", view radius 1, shaping 0.5 (undiscounted).
    # a steps right (d 2 -> 1): 0.5; b waits (d 3 -> 3): 0; c steps onto its goal: 1 + 0.5.
    # After the move a (0, 1) and b (1, 0) are 1 apart (Chebyshev), c (0, 6) is 5 and 6
    # away from them. With w = 0.5: a 0.5 + 0.5 * 0 = 0.5, b 0 + 0.5 * 0.5 = 0.25,
    # c 1.5 + 0 (no agent in view) = 1.5.
    kwargs = dict(num_agents=3, map_str="a.A..cC\nb..B...", max_steps=5, obs_radius=1)
    step = [[RIGHT, WAIT, RIGHT]]
    own = rewards(make_env("file", **kwargs, reward={"shaping": 0.5}), step)
    assert own[0].tolist() == pytest.approx([0.5, 0.0, 1.5])
    shared = rewards(make_env("file", **kwargs,
                              reward={"shaping": 0.5, "neighbour_weight": 0.5}), step)
    assert shared[0].tolist() == pytest.approx([0.5, 0.25, 1.5])


def test_neighbour_weight_counts_only_agents_within_the_view():
    # row 0 "a.A..cC", row 1 "...b..B"; a, b and c each step right: a (d 2 -> 1) 0.5,
    # b (d 3 -> 2) 0.5, c onto its goal 1.5. After the move a (0, 1), b (1, 4), c (0, 6):
    # a-b 3 apart, b-c 2, a-c 5. View radius 1: nobody in view, nothing shared. Radius 2:
    # b and c see each other, w = 0.5: a 0.5, b 0.5 + 0.5 * 1.5 = 1.25, c 1.5 + 0.5 * 0.5
    # = 1.75.
    step = [[RIGHT, RIGHT, RIGHT]]
    reward = {"shaping": 0.5, "neighbour_weight": 0.5}
    got = {radius: rewards(make_env("file", num_agents=3, map_str="a.A..cC\n...b..B",
                                    max_steps=5, obs_radius=radius, reward=reward), step)[0]
           for radius in (1, 2)}
    assert got[1].tolist() == pytest.approx([0.5, 0.5, 1.5])
    assert got[2].tolist() == pytest.approx([0.5, 1.25, 1.75])


def test_negative_neighbour_weight_is_refused_by_name():
    with pytest.raises(ConfigError, match="env.reward.neighbour_weight"):
        validate(to_dataclass({"env": {"reward": {"neighbour_weight": -0.5}}}))
