"""Prioritised planning: hand-worked passing manoeuvres, conflict-freedom, and plans that
run unchanged in the env under the collision system they were made for."""

import numpy as np
import pytest

from ucmar.envs.maps import MapInstance, generate
from ucmar.envs.pogema import PogemaBatch
from ucmar.envs.prioritised_planning import PrioritisedPlan, plan_prioritised

# A corridor of 5 cells with one pocket below its fourth cell:
#   . . . . .
#   # # # . #
CORRIDOR = np.array([[0, 0, 0, 0, 0],
                     [1, 1, 1, 0, 1]], dtype=bool)


def corridor_swap():
    """Agent 0 goes left to right, agent 1 right to left: they must pass at the pocket."""
    return MapInstance(CORRIDOR, starts=np.array([[0, 0], [0, 4]]),
                       goals=np.array([[0, 4], [0, 0]]), name="corridor")


def arrival(path, goal) -> int:
    """The first step from which ``path`` stays on ``goal``."""
    on = (path == goal).all(-1)
    return int(len(on) - np.argmin(on[::-1])) if on[-1] else -1


def assert_conflict_free(paths, following=True):
    n, steps = paths.shape[:2]
    for t in range(steps):
        cells = {tuple(p) for p in paths[:, t]}
        assert len(cells) == n, f"two agents share a cell at step {t}"
    for t in range(steps - 1):
        moves = np.abs(paths[:, t + 1] - paths[:, t]).sum(-1)
        assert (moves <= 1).all()
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                swap = (paths[i, t] == paths[j, t + 1]).all() and (paths[j, t] == paths[i, t + 1]).all()
                assert not swap, f"agents {i} and {j} swap at step {t}"
                if not following and moves[j]:
                    assert not (paths[i, t + 1] == paths[j, t]).all(), \
                        f"agent {i} enters the cell agent {j} leaves at step {t}"


def test_corridor_pass_by_hand():
    """Both trips are 4 long, so agent 0 (first in the stable order) goes straight and
    arrives at 4. Agent 1 must leave (0, 4) before step 4 and stand in the pocket (1, 3)
    while agent 0 passes (0, 3) at step 3; it re-enters (0, 3) at step 4, as agent 0 leaves
    it, and walks 3 cells left: it arrives at 7."""
    plan = plan_prioritised(corridor_swap(), horizon=12)
    assert plan.all_solved and plan.order == (0, 1) and plan.attempts == 1
    np.testing.assert_array_equal(plan.paths[0, :5], [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4]])
    assert arrival(plan.paths[0], [0, 4]) == 4
    assert arrival(plan.paths[1], [0, 0]) == 7
    assert (plan.paths[1] == [1, 3]).all(-1)[3]  # in the pocket while agent 0 passes
    assert_conflict_free(plan.paths)


def test_without_following_the_pass_takes_one_step_more():
    """Entering (0, 3) at step 4 follows agent 0 out of it; forbidden, agent 1 waits one
    more step in the pocket and arrives at 8."""
    plan = plan_prioritised(corridor_swap(), horizon=12, following=False)
    assert plan.all_solved
    assert arrival(plan.paths[1], [0, 0]) == 8
    assert_conflict_free(plan.paths, following=False)


def test_a_horizon_too_short_for_the_detour_fails_the_lower_agent():
    plan = plan_prioritised(corridor_swap(), horizon=6, attempts=3)
    assert plan.solved.sum() == 1 and plan.attempts == 3
    failed = int(np.flatnonzero(~plan.solved)[0])
    assert (plan.paths[failed] == plan.paths[failed, 0]).all()  # waits on its start


@pytest.mark.parametrize("following,expected", [(True, 3), (False, 4)])
def test_a_goal_is_taken_only_after_its_last_use_by_a_higher_agent(following, expected):
    """Agent 1's goal (0, 2) is one move from its start (1, 2), but agent 0 (the longer trip,
    planned first) crosses it at step 2: agent 1 may settle there only from step 3 on, as
    agent 0 leaves (a following move), or from step 4 when following is forbidden (then it
    may not stand there at step 1 either: agent 0 would follow it out)."""
    inst = MapInstance(CORRIDOR[:, [0, 1, 3, 2, 4]].copy(), starts=np.array([[0, 0], [1, 2]]),
                       goals=np.array([[0, 4], [0, 2]]))
    plan = plan_prioritised(inst, horizon=10, following=following)
    assert plan.all_solved and plan.order == (0, 1)
    assert arrival(plan.paths[0], [0, 4]) == 4
    assert arrival(plan.paths[1], [0, 2]) == expected
    if not following:  # not even a step up and back: agent 0 would follow it out of (0, 2)
        assert (plan.paths[1, :expected] == [1, 2]).all()
    assert_conflict_free(plan.paths, following=following)


def test_actions_move_the_paths():
    paths = np.array([[[0, 0], [0, 1], [1, 1], [1, 1], [1, 0], [0, 0]]])
    plan = PrioritisedPlan(paths, np.array([True]), (0,), 1)
    np.testing.assert_array_equal(plan.actions(), [[4, 2, 0, 3, 1]])  # right down wait left up


@pytest.mark.parametrize("collision_system,following",
                         [("soft", True), ("priority", False), ("block_both", False)])
def test_solved_plans_run_unchanged_in_the_env(collision_system, following):
    """10 agents on 12x12 random maps: the env moves every agent exactly along its plan
    (no refused move) and ends with all agents on their goals."""
    env = PogemaBatch("random", 10, size=12, seed=3, max_steps=64, on_target="nothing",
                      collision_system=collision_system, num_envs=3, density=0.2)
    env.reset()
    plans = [plan_prioritised(env.instance(b), 64, following=following) for b in range(3)]
    assert all(p.all_solved for p in plans)
    actions = np.stack([p.actions() for p in plans])
    for t in range(64):
        out = env.step(actions[:, :, t])
        for b in range(3):
            np.testing.assert_array_equal(out["position"][b], plans[b].paths[:, t + 1])
    assert out["collisions"].sum() == 0 and out["obstacle_bumps"].sum() == 0
    assert (out["position"] == out["goal"]).all()


def test_random_32_agent_plans_are_conflict_free():
    inst = generate("benchmark_random", 32, seed=11)
    plan = plan_prioritised(inst, 128)
    assert plan.solved.mean() > 0.9
    assert_conflict_free(plan.paths[plan.solved])


def test_bad_horizon_is_refused_by_name():
    with pytest.raises(ValueError, match="horizon=0"):
        plan_prioritised(corridor_swap(), horizon=0)
