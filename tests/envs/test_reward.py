"""The reward, by hand: potential-based shaping gamma * Phi(s') - Phi(s) with
Phi = -shaping * d (d the shortest-path distance to the goal), and the shared team reward."""

import pytest
import torch
from test_env import LEFT, RIGHT, WAIT, scripted

from ucmar import keys
from ucmar.config import ExperimentConfig, to_dataclass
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
