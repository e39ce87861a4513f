"""PIBT and LaCAM: hand-worked manoeuvres (an arrived agent stepping aside, passing at a
pocket, a rotation), conflict-freedom on random instances, plans that run unchanged in the
env under ``soft``, the expert option and its refusals."""

import numpy as np
import pytest

from ucmar.config import EXPERTS, ConfigError, ExperimentConfig, validate
from ucmar.envs.experts import plan_expert
from ucmar.envs.lacam import SearchPlan, plan_lacam, plan_pibt
from ucmar.envs.maps import MapInstance, generate
from ucmar.envs.pogema import PogemaBatch
from ucmar.envs.prioritised_planning import plan_prioritised


def assert_conflict_free(paths):
    """No two agents share a cell, none moves more than one cell, none swap."""
    n, steps = paths.shape[:2]
    for t in range(steps):
        assert len({tuple(p) for p in paths[:, t]}) == n, f"a vertex conflict at step {t}"
    for t in range(steps - 1):
        assert (np.abs(paths[:, t + 1] - paths[:, t]).sum(-1) <= 1).all()
        for i in range(n):
            for j in range(i + 1, n):
                assert not ((paths[i, t] == paths[j, t + 1]).all()
                            and (paths[j, t] == paths[i, t + 1]).all()), \
                    f"agents {i} and {j} swap at step {t}"


def run_in_env(inst: MapInstance, plan, horizon: int):
    """Play ``plan`` in ucmar's env under ``soft``; assert every move is carried out."""
    env = PogemaBatch("file", inst.num_agents, max_steps=horizon, on_target="nothing",
                      collision_system="soft", map_str=inst.to_map_string())
    env.fix_instances([inst])
    env.reset()
    out = None
    for t, action in enumerate(plan.actions().T):
        out = env.step(action[None])
        np.testing.assert_array_equal(out["position"][0], plan.paths[:, t + 1])
        if out["terminated"][0]:
            break
    assert out["collisions"].sum() == 0 and out["obstacle_bumps"].sum() == 0
    return out


# A corridor of 4 cells with one pocket below its second cell:
#   . . . .
#   # . # #
STEP_ASIDE = MapInstance(np.array([[0, 0, 0, 0], [1, 0, 1, 1]], dtype=bool),
                         starts=np.array([[0, 0], [0, 2]]), goals=np.array([[0, 3], [0, 1]]),
                         name="step-aside")


def test_prioritised_planning_cannot_solve_the_step_aside_corridor():
    """Agent 1's goal (0, 1) lies on agent 0's only way. Agent 0 first (the longer trip):
    it holds (0, 1) at step 1, (0, 2) at 2 and (0, 3) from 3 on, so agent 1, on (0, 2) at
    step 0, can neither stay nor go left (vertex conflicts) nor right (trapped in the dead
    end (0, 3)). Agent 1 first: it arrives at step 1 and is reserved there for good, so
    agent 0 cannot pass. Both orders fail: one agent solved at most."""
    plan = plan_prioritised(STEP_ASIDE, horizon=16, attempts=4)
    assert not plan.all_solved and plan.solved.sum() == 1


@pytest.mark.parametrize("planner", [plan_lacam, plan_pibt])
def test_the_arrived_agent_steps_off_its_goal_to_let_the_other_pass(planner):
    """Every solution takes agent 1 onto its goal (0, 1) (the only way to the pocket (1, 1)
    or to (0, 0)) and off it again while agent 0 passes; agent 0 needs 3 moves, and
    3 steps are not enough (at step 1 agent 1 would have to stand on (0, 2) or (0, 3),
    and agent 0 walks into both), so the makespan is at least 4. PIBT's first step: agent 0
    (the higher priority) takes (0, 1), so agent 1 stays on (0, 2)."""
    plan = planner(STEP_ASIDE, horizon=24, seed=0, attempts=10)
    assert plan.all_solved
    np.testing.assert_array_equal(plan.paths[:, 1], [[0, 1], [0, 2]])
    on_goal = (plan.paths[1] == [0, 1]).all(-1)
    first = int(np.argmax(on_goal))
    assert on_goal.any() and not on_goal[first:plan.arrival[1]].all()  # on, off, back
    assert plan.arrival.max() >= 4
    assert_conflict_free(plan.paths)
    run_in_env(STEP_ASIDE, plan, 24)


# The corridor of test_prioritised_planning, 5 cells with one pocket below its fourth cell:
#   . . . . .
#   # # # . #
POCKET = MapInstance(np.array([[0, 0, 0, 0, 0], [1, 1, 1, 0, 1]], dtype=bool),
                     starts=np.array([[0, 0], [0, 4]]), goals=np.array([[0, 4], [0, 0]]),
                     name="pocket")


@pytest.mark.parametrize("planner", [plan_lacam, plan_pibt])
def test_a_swap_in_a_corridor_passes_at_the_pocket(planner):
    """The two must pass, and only the pocket (1, 3) lets them. If agent 1 waits in it,
    agent 0 leaves (0, 3) at step 4 at the earliest and agent 1 walks 3 more cells: it
    arrives at 7 or later; if agent 0 waits in it, agent 1 passes (0, 3) at step 4 at the
    earliest (agent 0 enters the pocket from it at 4) and arrives at 7 or later too. So
    agent 1 arrives no earlier than 7 and agent 0 no earlier than 4 (prioritised planning
    reaches both bounds). PIBT's first steps (equal priorities, agent 0 first): both
    advance, then agent 0 takes (0, 2) and agent 1 waits on (0, 3); at step 3 agent 0
    enters (0, 3) and pushes agent 1 to the pocket or to (0, 4)."""
    plan = planner(POCKET, horizon=32, seed=0, attempts=10)
    assert plan.all_solved
    np.testing.assert_array_equal(plan.paths[:, 1], [[0, 1], [0, 3]])
    np.testing.assert_array_equal(plan.paths[:, 2], [[0, 2], [0, 3]])
    np.testing.assert_array_equal(plan.paths[0, 3], [0, 3])
    assert tuple(plan.paths[1, 3]) in {(1, 3), (0, 4)}
    assert plan.arrival[0] >= 4 and plan.arrival[1] >= 7
    assert_conflict_free(plan.paths)
    run_in_env(POCKET, plan, 32)


def test_a_rotation_of_four_is_planned_and_soft_carries_it_out():
    """Four agents fill the left 2 x 2 block of a 2 x 4 map, each with its goal on the next
    cell clockwise. Every agent's goal is one move away and held by the next agent, so
    PIBT's pushes go round the ring: agent 0 pushes 1, 1 pushes 2, 2 pushes 3, and 3 enters
    agent 0's cell as 0 leaves it. All four rotate at once (a cycle of following moves, no
    swap): makespan 1, sum of costs 4. POGEMA's ``soft`` system carries it out."""
    ring = np.array([[0, 0], [0, 1], [1, 1], [1, 0]])
    inst = MapInstance(np.zeros((2, 4), dtype=bool), starts=ring,
                       goals=np.roll(ring, -1, axis=0), name="rotation")
    for planner in (plan_lacam, plan_pibt):
        plan = planner(inst, horizon=4)
        assert plan.all_solved
        np.testing.assert_array_equal(plan.arrival, [1, 1, 1, 1])
        np.testing.assert_array_equal(plan.actions()[:, 0], [4, 2, 3, 1])  # right down left up
        out = run_in_env(inst, plan, 4)
        assert (out["position"][0] == inst.goals).all() and out["terminated"][0]


def test_an_unsolvable_instance_falls_back_honestly():
    """Two agents on a line of three cells with exchanged ends can never pass: LaCAM
    exhausts the few configurations, returns PIBT's rollout and says it is not solved."""
    inst = MapInstance(np.zeros((1, 3), dtype=bool), starts=np.array([[0, 0], [0, 2]]),
                       goals=np.array([[0, 2], [0, 0]]), name="line")
    plan = plan_lacam(inst, horizon=8, attempts=2)
    assert plan.planner == "pibt" and not plan.all_solved
    assert plan.paths.shape == (2, 9, 2)
    assert_conflict_free(plan.paths)
    np.testing.assert_array_equal(plan.arrival[~plan.solved], -1)


@pytest.mark.parametrize("family,n,seed", [("benchmark_random", 64, 4), ("benchmark_random", 32, 11),
                                           ("benchmark_mazes", 24, 5)])
def test_plans_on_benchmark_instances_are_conflict_free_and_run_unchanged(family, n, seed):
    """The invariant on random instances, solved or not: no vertex or swap conflict, every
    move carried out by the env under soft."""
    inst = generate(family, n, seed=seed, pad=False)
    for planner in (plan_lacam, plan_pibt):
        plan = planner(inst, 128, seed=seed, attempts=2)
        assert_conflict_free(plan.paths)
        out = run_in_env(inst, plan, 128)
        on_goal = (out["position"][0] == inst.goals).all(-1)
        np.testing.assert_array_equal(on_goal, plan.solved)


def test_lacam_solves_a_64_agent_random_instance_that_prioritised_planning_does_not():
    inst = generate("benchmark_random", 64, seed=2**32 + 1, pad=False)
    assert not plan_prioritised(inst, 128, attempts=2).all_solved
    plan = plan_lacam(inst, 128)
    assert plan.all_solved and plan.planner == "lacam"


def test_plans_are_deterministic_in_the_seed():
    inst = generate("benchmark_random", 32, seed=7, pad=False)
    for planner in (plan_lacam, plan_pibt):
        a, b = planner(inst, 128, seed=3), planner(inst, 128, seed=3)
        np.testing.assert_array_equal(a.paths, b.paths)


def test_actions_and_arrival_of_a_plan():
    paths = np.array([[[0, 0], [0, 1], [1, 1], [1, 1], [1, 0], [1, 0]],
                      [[2, 2], [2, 2], [2, 2], [2, 2], [2, 2], [2, 2]]])
    plan = SearchPlan(paths, np.array([True, False]), "pibt", 0, 1)
    np.testing.assert_array_equal(plan.actions(), [[4, 2, 0, 3, 0], [0, 0, 0, 0, 0]])
    np.testing.assert_array_equal(plan.arrival, [4, -1])


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match="horizon=0"):
        plan_lacam(POCKET, horizon=0)
    with pytest.raises(ValueError, match="attempts=0"):
        plan_pibt(POCKET, horizon=8, attempts=0)
    with pytest.raises(ValueError, match="max_nodes=0"):
        plan_lacam(POCKET, horizon=8, max_nodes=0)
    with pytest.raises(ValueError, match="following=False"):
        plan_pibt(POCKET, horizon=8, following=False)
    with pytest.raises(ValueError, match=r"expert='astar' is not valid; expected one of "
                                         r"\['prioritised', 'lacam', 'pibt'\]"):
        plan_expert("astar", POCKET, 8)


def test_every_expert_dispatches_and_the_default_is_prioritised():
    assert ExperimentConfig().algo.imitation.expert == "prioritised"
    for expert in EXPERTS:
        plan = plan_expert(expert, POCKET, 16, seed=0, attempts=2)
        assert plan.all_solved and plan.actions().shape == (2, 16)


def test_the_expert_option_is_validated():
    cfg = ExperimentConfig()
    cfg.algo.imitation.expert = "astar"
    with pytest.raises(ConfigError) as err:
        validate(cfg)
    message = str(err.value)
    assert "\n" not in message and "algo.imitation.expert='astar'" in message
    assert "['prioritised', 'lacam', 'pibt']" in message
    cfg = ExperimentConfig()
    cfg.algo.imitation.expert, cfg.algo.imitation.episodes = "lacam", 4
    cfg.env.collision_system = "priority"
    with pytest.raises(ConfigError, match="algo.imitation.expert='lacam'.*soft"):
        validate(cfg)
    cfg.env.collision_system = "soft"
    validate(cfg)
