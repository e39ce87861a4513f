"""Prioritised planning (PP): a centralised MAPF planner for demonstrations and a reference.

Agents are planned one at a time, in a priority order, each by space-time A* (states
``(t, cell)``, one time step per move or wait, heuristic: the static shortest-path distance)
around a reservation table of the paths already planned (Silver 2005, "Cooperative
pathfinding"; Erdmann & Lozano-Perez 1987). A planned path may not enter a cell another
agent holds at the same step (vertex conflict) nor swap cells with one (edge conflict);
following an agent into the cell it leaves is allowed unless ``following=False``. These are
exactly the conflicts that POGEMA's ``soft`` collision system refuses, so a solved plan runs
unchanged under it; its ``priority`` and ``block_both`` systems also refuse following moves,
so plans for them are made with ``following=False``. An
agent stays on its goal once it has arrived (``on_target="nothing"``): its goal is reserved
from its arrival on, and an agent may only end its path on its goal after every
reservation of that cell by an agent of higher priority.

PP is incomplete: an order can fail where another succeeds, so :func:`plan_prioritised`
tries random orders until one solves the instance. numpy and ``heapq`` only; not in the
paper (it is where a policy can imitate coordination from, as PRIMAL and SCRIMP do).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from ucmar.envs.guidance import FAR, goal_distances
from ucmar.envs.maps import MapInstance
from ucmar.envs.moves import ACTION_STEPS

# the action that undoes each action (ACTION_STEPS: ucmar.envs.moves)
_OPPOSITE = tuple(ACTION_STEPS.index((-dr, -dc)) for dr, dc in ACTION_STEPS)


@dataclass(frozen=True)
class PrioritisedPlan:
    """The outcome of :func:`plan_prioritised`.

    Attributes:
        paths: ``(N, T + 1, 2)`` int64 ``(row, col)`` of every agent at steps ``0..T``;
            an agent that arrived stays on its goal, one without a path waits on its start.
        solved: ``(N,)`` bool, True where the agent's path ends on its goal.
        order: the priority order of the returned attempt (highest first).
        attempts: how many orders were tried.
    """

    paths: np.ndarray
    solved: np.ndarray
    order: tuple[int, ...]
    attempts: int

    @property
    def all_solved(self) -> bool:
        return bool(self.solved.all())

    def actions(self) -> np.ndarray:
        """``(N, T)`` int64: the action that takes each agent from ``paths[:, t]`` to
        ``paths[:, t + 1]`` (0 = wait)."""
        delta = np.diff(self.paths, axis=1)  # (N, T, 2)
        table = np.array(ACTION_STEPS)
        match = (delta[:, :, None, :] == table[None, None]).all(-1)  # (N, T, 5)
        if not match.any(-1).all():
            raise ValueError("a path moves more than one cell in one step")
        return match.argmax(-1).astype(np.int64)


class _Reservations:
    """The cells and moves that planned agents hold, over steps ``0..horizon``."""

    def __init__(self, shape: tuple[int, int], horizon: int):
        self.horizon = horizon
        self.vertex = np.zeros((horizon + 1, *shape), dtype=bool)
        # edge[t, r, c, a]: action a from (r, c) at step t would swap with a planned agent
        self.edge = np.zeros((horizon, *shape, len(ACTION_STEPS)), dtype=bool)
        self.last = np.full(shape, -1, dtype=np.int64)  # last step at which a cell is held

    def add(self, path: np.ndarray) -> None:
        t = np.arange(len(path))
        self.vertex[t, path[:, 0], path[:, 1]] = True
        np.maximum.at(self.last, (path[:, 0], path[:, 1]), t)
        for s in range(len(path) - 1):
            (r0, c0), (r1, c1) = path[s], path[s + 1]
            if (r0, c0) != (r1, c1):
                a = ACTION_STEPS.index((int(r1 - r0), int(c1 - c0)))
                self.edge[s, r1, c1, _OPPOSITE[a]] = True


def space_time_astar(free: np.ndarray, start, goal, dist: np.ndarray,
                     reserved: _Reservations, following: bool = True) -> np.ndarray | None:
    """The earliest-arriving path from ``start`` to ``goal`` that avoids ``reserved``, as
    ``(T + 1, 2)`` positions (held on the goal after arrival), or ``None`` if there is none
    within the horizon ``T``. ``free``: ``(H, W)`` bool; ``dist``: ``(H, W)`` static moves
    to ``goal`` (the admissible, consistent heuristic). ``following=False`` also forbids
    entering a cell that a planned agent holds the step before, and holding one that a
    planned agent enters the step after."""
    horizon, (h, w) = reserved.horizon, free.shape
    start, goal = (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))
    if dist[start] >= FAR or reserved.vertex[0][start]:
        return None
    if not following and horizon >= 1 and reserved.vertex[1][start]:
        return None  # a planned agent enters the start at once: it would follow this one
    earliest_end = int(reserved.last[goal]) + 1  # stay on the goal only after its last use
    seen = np.zeros((horizon + 1, h, w), dtype=bool)
    parent: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    frontier = [(int(dist[start]), 0, start[0], start[1])]
    vertex, edge = reserved.vertex, reserved.edge
    while frontier:
        _, t, r, c = heapq.heappop(frontier)
        if seen[t, r, c]:
            continue
        seen[t, r, c] = True
        if (r, c) == goal and t >= earliest_end:
            return _unwind(parent, (t, r, c), horizon)
        if t == horizon:
            continue
        for a, (dr, dc) in enumerate(ACTION_STEPS):
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w) or not free[nr, nc]:
                continue
            if seen[t + 1, nr, nc] or vertex[t + 1, nr, nc] or edge[t, r, c, a]:
                continue
            # no following, either way: not into a cell a planned agent left, nor into
            # one it enters next (it would follow this agent out, or collide)
            if not following and ((a and vertex[t, nr, nc])
                                  or (t + 2 <= horizon and vertex[t + 2, nr, nc])):
                continue
            d = int(dist[nr, nc])
            if t + 1 + d > horizon:
                continue
            parent.setdefault((t + 1, nr, nc), (t, r, c))
            heapq.heappush(frontier, (t + 1 + d, t + 1, nr, nc))
    return None


def _unwind(parent, node, horizon: int) -> np.ndarray:
    cells = [node]
    while cells[-1][0] > 0:
        cells.append(parent[cells[-1]])
    path = np.array([(r, c) for _, r, c in reversed(cells)], dtype=np.int64)
    return np.concatenate([path, np.repeat(path[-1:], horizon + 1 - len(path), 0)])


def plan_prioritised(instance: MapInstance, horizon: int, seed: int = 0, attempts: int = 10,
                     following: bool = True) -> PrioritisedPlan:
    """Plan every agent of ``instance`` within ``horizon`` steps by prioritised planning.

    The first order is by decreasing shortest-path distance (the long trips first); each
    further attempt, up to ``attempts``, draws a random order from ``seed``. Returns the
    first order that solves every agent, else the attempt that solved the most (its
    failed agents wait on their starts, reserved after the others are planned).
    ``following``: see :func:`space_time_astar` (``collision_system != "soft"``: False).
    """
    if horizon < 1 or attempts < 1:
        raise ValueError(f"horizon={horizon!r} and attempts={attempts!r} must be >= 1")
    free = ~np.asarray(instance.obstacles, dtype=bool)
    starts, goals = np.asarray(instance.starts), np.asarray(instance.goals)
    dist = goal_distances(instance.obstacles, goals)  # FAR on walls and cut-off cells
    n = len(starts)
    rng = np.random.default_rng(seed)
    first = np.argsort(-dist[np.arange(n), starts[:, 0], starts[:, 1]], kind="stable")
    best = None
    for attempt in range(attempts):
        order = first if attempt == 0 else rng.permutation(n)
        reserved = _Reservations(free.shape, horizon)
        paths = np.repeat(starts[:, None, :], horizon + 1, 1)
        solved = np.zeros(n, dtype=bool)
        for i in order:
            path = space_time_astar(free, starts[i], goals[i], dist[i], reserved, following)
            if path is not None:
                paths[i], solved[i] = path, True
                reserved.add(path)
        for i in np.flatnonzero(~solved):
            reserved.add(paths[i])
        plan = PrioritisedPlan(paths, solved, tuple(int(i) for i in order), attempt + 1)
        if plan.all_solved:
            return plan
        if best is None or solved.sum() > best.solved.sum():
            best = plan
    return PrioritisedPlan(best.paths, best.solved, best.order, attempts)
