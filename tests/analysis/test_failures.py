"""Failure classes on hand-built instances whose answer is known, the information-limited
planner by hand, and the command on a real tiny run."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from ucmar import keys
from ucmar.analysis import failures as F
from ucmar.config import EnvConfig
from ucmar.evaluation import AStarPolicy, evaluate_policy
from ucmar.view_planner import ViewAStarPolicy, view_plan

WAIT, UP, DOWN, LEFT, RIGHT = range(5)


def file_env(map_str, num_agents, obs_radius=5, max_steps=16):
    return EnvConfig(family="file", size=None, num_agents=num_agents, max_steps=max_steps,
                     obs_radius=obs_radius, map_options={"map_str": map_str})


def play_one(policy, env, probe=32):
    (episode,) = F.play(policy, env, episodes=1, num_envs=1, seed=0, probe=probe)
    return episode


class Scripted(TensorDictModuleBase):
    """Every agent takes ``rule(step_count)``."""

    def __init__(self, rule):
        super().__init__()
        self.in_keys, self.out_keys, self.rule = [keys.ACTIVE, keys.STEP_COUNT], [keys.ACTION], rule

    def forward(self, td):
        step = int(td.get(keys.STEP_COUNT).reshape(-1)[0])
        td.set(keys.ACTION, torch.full(td.get(keys.ACTIVE).shape, self.rule(step)))
        return td


# --------------------------------------------------------------------------- the planner


def view(side, walls=(), goal=(0, 0)):
    obs = np.zeros((1, 3, side, side), dtype=np.float32)
    for r, c in walls:
        obs[0, 0, r, c] = 1.0
    obs[0, 2, goal[0], goal[1]] = 1.0
    return obs


def test_planner_takes_a_shortest_first_step_ties_to_up():
    # 5x5 view, centre (2, 2); goal (0, 4): up and right both shorten; up comes first
    assert view_plan(view(5, goal=(0, 4))).tolist() == [UP]
    # goal straight above behind a wall at (1, 2): round it, 4 steps either side; the
    # first steps left and right tie, left comes first
    assert view_plan(view(5, walls=[(1, 2)], goal=(0, 2))).tolist() == [LEFT]


def test_planner_on_its_goal_waits_and_a_walled_target_is_approached_not_entered():
    assert view_plan(view(3, goal=(1, 1))).tolist() == [WAIT]
    # the clipped goal lies on the wall right of the centre: it stands next to it
    assert view_plan(view(3, walls=[(1, 2)], goal=(1, 2))).tolist() == [WAIT]


def test_planner_cut_off_heads_for_the_nearest_reachable_cell():
    # 5x5, the centre walled in except upward; goal (4, 2) below behind the walls.
    # reachable: (1, 2) and (0, 0..4) (row 0 open); Manhattan to (4, 2): (1, 2) -> 3,
    # nearest of all reachable cells, so the plan steps up towards it
    walls = [(2, 1), (2, 3), (3, 2), (1, 1), (1, 3)]
    assert view_plan(view(5, walls=walls, goal=(4, 2))).tolist() == [UP]


def test_exploring_planner_is_the_plan_at_zero_and_uniform_at_one():
    obs = torch.from_numpy(np.repeat(view(5, goal=(0, 4)), 1000, 0))
    td = TensorDict({keys.OBSERVATION: obs, keys.ACTIVE: torch.ones(1000, dtype=torch.bool)},
                    batch_size=[1000])
    assert (ViewAStarPolicy(0.0)(td.clone()).get(keys.ACTION) == UP).all()
    counts = torch.bincount(ViewAStarPolicy(1.0)(td.clone()).get(keys.ACTION), minlength=5)
    assert counts.min() > 150 and counts.max() < 250  # 200 each expected
    with pytest.raises(ValueError, match="explore"):
        ViewAStarPolicy(1.5)


# --------------------------------------------------------------------------- the classes


def test_corridor_facing_agents_are_deadlocked():
    # 1-wide corridor, a goes right to A, b left to B: they meet and push forever
    # (a's first step counts as progress in a window from step 0: classify at 32)
    env = file_env("Ba.bA", 2, max_steps=32)
    ep = play_one(ViewAStarPolicy(), env, probe=64)
    assert F.classify(ep, 32) == ["blocked", "blocked"]
    assert ep.refused[-8:].all()  # every late move refused because of the other agent


def test_goal_outside_the_view_behind_a_wall():
    # R = 1: a sees a 3x3 window; its goal is 5 cells right. The clipped goal lands on the
    # wall at (1, 2), so the memoryless planner stops in front of it; POGEMA's A* (true
    # goal, memory) walks round through row 0 and arrives
    env = file_env("......\na.#..A\n#.#...", 1, obs_radius=1, max_steps=16)
    ep = play_one(ViewAStarPolicy(), env)
    assert F.classify(ep, 16) == ["goal_never_in_view"]
    assert (ep.positions[2:, 0] == (1, 1)).all()
    full = play_one(AStarPolicy(1), env)
    assert F.classify(full, 16) == [None]  # arrived within 16 steps (shortest path: 7)


def test_an_agent_alternating_two_cells_oscillates():
    env = file_env("a...A", 1)
    ep = play_one(Scripted(lambda t: RIGHT if t % 2 == 0 else LEFT), env)
    assert len({tuple(p) for p in ep.positions[:, 0].tolist()}) == 2
    assert F.classify(ep, 16) == ["oscillating"]


def test_a_slow_agent_is_too_slow_at_a_short_horizon_and_arrives_at_a_long_one():
    # one step right every 5 steps: 4 cells take 20 steps
    env = file_env("a...A", 1)
    ep = play_one(Scripted(lambda t: RIGHT if t % 5 == 4 else WAIT), env)
    assert ep.arrival.tolist() == [20]
    assert F.classify(ep, 16) == ["too_slow"]
    assert F.classify(ep, 20) == [None]


def test_waiting_in_front_of_an_agent_on_the_only_shortest_step_is_a_block():
    # hand-built: agent 0 at (0, 0), goal (0, 2); agent 1 stands on (0, 1) (its goal is
    # (1, 1), it never moves); agent 0 waits 16 steps: no refused move, but the one cell
    # that shortens its distance is held every step
    t = 16
    positions = np.zeros((t + 1, 2, 2), dtype=np.int64)
    positions[:, 1] = (0, 1)
    ep = F.Episode(positions=positions, active=np.ones((t + 1, 2), bool),
                   refused=np.zeros((t, 2), bool), arrival=np.zeros(2, np.int64),
                   goals=np.array([[0, 2], [1, 1]]), obstacles=np.zeros((2, 3), bool),
                   obs_radius=5)
    assert F.classify(ep, t) == ["blocked", "oscillating"]


def test_counts_add_up_and_match_the_evaluation_at_the_trained_horizon():
    # the first 16 steps of a 32-step probe are the 16-step episode: the planner's success
    # rate at horizon 16 equals what evaluate_policy measures on the same instances
    env = EnvConfig(family="random", num_agents=3, size=8, max_steps=16,
                    map_options={"density": 0.2})
    eps = F.play(ViewAStarPolicy(), env, episodes=6, num_envs=3, seed=1, probe=32)
    counts = F.count_classes(eps, 16)
    assert counts["agents"] == 18
    assert counts["arrived"] + sum(counts[c] for c in F.CLASSES) == 18
    reference = evaluate_policy(ViewAStarPolicy(), env, episodes=6, num_envs=3, seed=1)
    sr = reference.episodes["success_rate"].mean().item()
    assert counts["arrived"] / 18 == pytest.approx(sr)


def test_command_writes_the_table(tiny_run, tmp_path):
    rows = F.main([f"checkpoint={tiny_run / 'checkpoint.pt'}", "episodes=2", "num_envs=2",
                   "horizons=8,16", f"out={tmp_path}", "references=false"])
    assert [(r["actions"], r["horizon"]) for r in rows] == [
        ("greedy", 8), ("greedy", 16), ("sampled", 8), ("sampled", 16)]
    for r in rows:
        assert r["success_rate"] + sum(r[c] for c in F.CLASSES) == pytest.approx(1.0)
    assert (tmp_path / "failures.md").read_text().count("| ucmar |") == 4
