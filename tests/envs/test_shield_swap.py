"""PIBT's swap operation in the collision shield (ucmar.envs.shield_swap), read from the
views: two agents facing each other in a corridor, worked by hand (plain PIBT pushes the
other into the dead end; with the swap the pusher steps back and pulls it out), the same
corridor played to the end, what a view tells (walls, an agent's own guidance, nothing out
of view), the pulling agent's order, and the invariants on many random steps."""

import numpy as np
from helpers import distances, views

from ucmar.envs.collision_shield import (
    ShieldPriorities,
    action_preferences,
    local_shield_actions,
    shield_actions,
    shield_step,
)
from ucmar.envs.moves import ACTION_STEPS
from ucmar.envs.shield_swap import SwapView, swap_order

WAIT, UP, DOWN, LEFT, RIGHT = range(5)
# a corridor one cell wide, (1, 0)-(1, 3), closed on the left, opening at (1, 4)
CORRIDOR = np.array([[1, 1, 1, 1, 0, 1],
                     [0, 0, 0, 0, 0, 0],
                     [1, 1, 1, 1, 0, 1]])


def nearest_first(grid, positions, goals):
    """``(N, 5)``: each agent's actions by the distance they leave it from its goal (off
    the map: last), ties in action order, as PIBT ranks them."""
    h, w = grid.shape
    out = []
    for (r, c), goal in zip(positions, goals):
        dist = distances(grid, tuple(goal))
        cost = [dist[r + dr, c + dc] if 0 <= r + dr < h and 0 <= c + dc < w else 10**6
                for dr, dc in ACTION_STEPS]
        out.append(sorted(range(5), key=lambda a, cost=cost: (cost[a], a)))
    return np.array(out)


def walls_of(grid, positions):
    h, w = grid.shape
    return np.array([[not (0 <= r + dr < h and 0 <= c + dc < w) or bool(grid[r + dr, c + dc])
                      for dr, dc in ACTION_STEPS] for r, c in positions])


def step(grid, positions, goals, priorities, swap, radius=2, local=False):
    positions, goals = np.array(positions), np.array(goals)
    walls, guidance = views(grid, positions, goals, radius)
    arguments = (positions[None], np.ones((1, len(positions)), bool),
                 walls_of(grid, positions)[None], nearest_first(grid, positions, goals)[None],
                 np.array(priorities, float)[None])
    view = [SwapView(positions, walls, guidance, goals)] if swap else None
    if local:
        return local_shield_actions(*arguments, radius=radius, swap=view)[0]
    return shield_actions(*arguments, swap=view)[0]


def test_facing_in_a_corridor_the_pusher_steps_back_and_pulls_the_other_out():
    # A (higher priority) on (1, 2) heads for the dead end (1, 0); B on (1, 1) heads out,
    # for (1, 5). Plain PIBT: A takes B's cell and pushes B into the dead end (B may not
    # swap with A nor stay). With the swap: pushing B ahead ends with B having to come back
    # past A (the corridor closes at (1, 0)), and behind A the corridor opens at (1, 4);
    # so A steps back (right, its least preferred move but waiting) and B follows it.
    positions, goals = [(1, 2), (1, 1)], [(1, 0), (1, 5)]
    for local in (False, True):
        assert step(CORRIDOR, positions, goals, [2.0, 1.0], swap=False,
                    local=local).tolist() == [LEFT, LEFT]
        assert step(CORRIDOR, positions, goals, [2.0, 1.0], swap=True,
                    local=local).tolist() == [RIGHT, RIGHT]


def test_a_swap_is_made_where_no_conflict_shows_and_the_local_step_makes_it_too():
    # as above, but B's first choice is to go deeper (left, away from its goal): A would
    # follow B in, a step with no conflict that plain PIBT leaves as it is. The swap test
    # sees that B must come back past A and turns it round, in both forms of the shield.
    positions, goals = np.array([(1, 3), (1, 2)]), np.array([(1, 0), (1, 4)])
    walls, guidance = views(CORRIDOR, positions, goals, 2)
    prefs = np.array([[LEFT, WAIT, RIGHT, UP, DOWN], [LEFT, WAIT, RIGHT, UP, DOWN]])
    arguments = (positions[None], np.ones((1, 2), bool), walls_of(CORRIDOR, positions)[None],
                 prefs[None], np.array([[2.0, 1.0]]))
    view = [SwapView(positions, walls, guidance, goals)]
    assert shield_actions(*arguments)[0].tolist() == [LEFT, LEFT]
    assert local_shield_actions(*arguments, radius=2)[0].tolist() == [LEFT, LEFT]
    assert shield_actions(*arguments, swap=view)[0].tolist() == [RIGHT, RIGHT]
    assert local_shield_actions(*arguments, radius=2, swap=view)[0].tolist() == [RIGHT, RIGHT]


def test_no_swap_where_the_pushed_agent_can_step_aside():
    # A on (1, 5) heads into the corridor, B stands on the junction (1, 4) on its way to
    # (0, 4): pushed ahead, B has three ways on, so A pushes as in plain PIBT (B goes up)
    positions, goals = [(1, 5), (1, 4)], [(1, 1), (0, 4)]
    expected = [LEFT, UP]
    assert step(CORRIDOR, positions, goals, [2.0, 1.0], swap=False).tolist() == expected
    assert step(CORRIDOR, positions, goals, [2.0, 1.0], swap=True).tolist() == expected


def play(grid, positions, goals, swap, steps, radius=3):
    """The agents' cells after each shielded step (PIBT's priorities, nearest first; views
    of ``radius``, which here cover the corridor)."""
    positions, goals = np.array(positions), np.array(goals)
    priorities = ShieldPriorities()
    trail = []
    for t in range(steps):
        walls, guidance = views(grid, positions, goals, radius)
        prefs = nearest_first(grid, positions, goals)
        logits = -np.argsort(prefs, -1).astype(float)  # the rank order as logits
        actions = shield_step(priorities, prefs[None, :, 0], logits[None], walls[None],
                              positions[None], goals[None], np.ones((1, len(positions)), bool),
                              np.array([t == 0]), guidance=guidance[None] if swap else None)[0]
        positions = positions + np.array(ACTION_STEPS)[actions]
        trail.append([tuple(p) for p in positions.tolist()])
    return trail


def test_the_corridor_is_cleared_with_the_swap():
    # A on (1, 3) heads for the dead end (1, 0), B on (1, 2) for the junction (1, 4); A
    # starts farther from its goal, so PIBT's priorities put it first at every step. With
    # the swap A backs up to the junction pulling B, steps aside, and both are home within
    # 10 steps. Without it A pushes B to the end of the corridor and then waits behind it
    # for good: B can neither come back past A nor stay where A wants to go.
    goals = [(1, 0), (1, 4)]
    with_swap = play(CORRIDOR, [(1, 3), (1, 2)], goals, swap=True, steps=10)
    assert with_swap[0] == [(1, 4), (1, 3)]
    assert with_swap[-1] == goals
    without = play(CORRIDOR, [(1, 3), (1, 2)], goals, swap=False, steps=40)
    assert without[:2] == [[(1, 2), (1, 1)], [(1, 1), (1, 0)]]
    assert without[-1] == [(1, 1), (1, 0)] and goals not in without


def test_what_a_view_tells():
    positions, goals = np.array([(1, 2), (1, 1)]), np.array([(1, 0), (1, 5)])
    walls, guidance = views(CORRIDOR, positions, goals, 2)
    view = SwapView(positions, walls, guidance, goals)
    assert not view.free((0, 1)) and view.free((1, 3)) and view.free((0, 4))
    assert not view.free((1, -1))  # off the map, drawn as a wall in B's view
    assert not view.free((1, 7))  # in no view: counted as a wall
    assert view.neighbours((1, 1)) == [(1, 0), (1, 2)]
    assert view.neighbours((1, 4)) == [(0, 4), (2, 4), (1, 3)]  # (1, 5): in no view
    # each agent's own guidance: A nearer its goal going left, B going right
    assert view.nearer(0, (1, 3), (1, 2)) and not view.nearer(0, (1, 2), (1, 3))
    assert view.nearer(1, (1, 0), (1, 1)) and not view.nearer(1, (1, 1), (1, 0))
    # (1, 4) is in A's view, not in B's: B's guidance there is unknown, so not nearer
    assert view.nearer(0, (1, 4), (1, 3)) and not view.nearer(1, (1, 4), (1, 5))


def test_the_pulling_agents_order():
    assert swap_order([LEFT, WAIT, RIGHT]) == [RIGHT, WAIT, LEFT]
    assert swap_order([UP, RIGHT, WAIT, DOWN, LEFT]) == [LEFT, DOWN, RIGHT, WAIT, UP]
    assert swap_order([UP, WAIT]) == [WAIT, UP]


def test_many_random_steps_with_the_swap_hold_the_invariants():
    rng = np.random.default_rng(1)
    for trial in range(150):
        h, w = rng.integers(3, 9, size=2)
        grid = (rng.random((h, w)) < 0.3).astype(int)
        free = np.argwhere(grid == 0)
        n = int(rng.integers(1, min(len(free), 20) + 1))
        positions = free[rng.choice(len(free), n, replace=False)]
        goals = free[rng.choice(len(free), n)]
        walls, _ = views(grid, positions, goals, 2)
        guidance = rng.random((n, 4, 5, 5)) < 0.5  # any bits: the step must stay legal
        prefs = action_preferences(rng.integers(0, 5, size=n), rng.normal(size=(n, 5)))
        arguments = (positions[None], np.ones((1, n), bool), walls_of(grid, positions)[None],
                     prefs[None], rng.random((1, n)) * 10)
        view = [SwapView(positions, walls, guidance, goals)]
        for actions in (shield_actions(*arguments, swap=view)[0],
                        local_shield_actions(*arguments, radius=2, swap=view)[0]):
            after = positions + np.array(ACTION_STEPS)[actions]
            assert ((after >= 0) & (after < [h, w])).all()
            assert not grid[after[:, 0], after[:, 1]].any()
        actions = shield_actions(*arguments, swap=view)[0]  # the instance's step: no conflict
        after = positions + np.array(ACTION_STEPS)[actions]
        assert len({tuple(p) for p in after}) == n, trial
        index = {tuple(p): i for i, p in enumerate(positions)}
        for i in range(n):
            j = index.get(tuple(after[i]))
            if j is not None and j != i:
                assert tuple(after[j]) != tuple(positions[i]), trial
