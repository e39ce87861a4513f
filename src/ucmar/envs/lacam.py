"""PIBT and LaCAM: centralised MAPF planners that move arrived agents off their goals.

* **PIBT**, priority inheritance with backtracking (Okumura, Machida, Defago & Tamura 2022,
  "Priority inheritance with backtracking for iterative multi-agent path finding", AIJ;
  IJCAI 2019), makes one step of every agent at a time. Agents are taken in decreasing
  priority; each picks, among its cell and the free neighbours, the one nearest its goal
  (static shortest-path distance; ties: a cell no agent stands on, then at random). An
  agent standing on the chosen cell inherits the priority and must move first, recursively;
  if it cannot move anywhere, the one that pushed it tries its next cell (backtracking).
  An agent's priority grows by one at each step it is off its goal and drops back to its
  fractional part on it, so an arrived agent yields to the others and steps aside.
* **LaCAM**, lazy constraints addition search (Okumura 2023, "LaCAM: search-based algorithm
  for quick multi-agent pathfinding", AAAI), searches depth-first over configurations (every
  agent's cell). A configuration's successors are generated lazily: each visit takes the
  next node of a breadth-first tree of constraints ("agent ``i`` goes to cell ``u``", added
  one agent at a time in priority order) and runs PIBT for the unconstrained agents, so the
  first successor tried is PIBT's own step. It is complete on the configurations it may
  visit; here they are those reachable within the horizon (a configuration whose farthest
  agent cannot reach its goal in the steps left is dropped).

One step of either planner never makes two agents share a cell (vertex conflict) nor swap
cells (edge conflict): the two conflicts that POGEMA's ``soft`` collision system refuses.
It allows following an agent into the cell it leaves and rotating along a cycle of four or
more agents (each enters a cell its occupant leaves, no two swap), and so do these planners,
so their plans run unchanged in ucmar's env under ``soft`` with ``on_target="nothing"``
(agents stay on the map after arriving). ``priority`` and ``block_both`` refuse following
moves, which PIBT's pushes rely on: the planners refuse ``following=False``.

numpy and the standard library only; the moves are POGEMA's (``ACTION_STEPS``, from
``GridConfig.MOVES``) and the distances :func:`ucmar.envs.guidance.goal_distances`.
"""

from __future__ import annotations

import random
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from ucmar.envs.guidance import FAR, goal_distances
from ucmar.envs.maps import MapInstance
from ucmar.envs.moves import ACTION_STEPS
from ucmar.envs.pibt_swap import CorridorSwap

__all__ = ["SearchPlan", "plan_lacam", "plan_pibt"]


@dataclass(frozen=True)
class SearchPlan:
    """The outcome of :func:`plan_lacam` or :func:`plan_pibt` (the interface of
    :class:`~ucmar.envs.prioritised_planning.PrioritisedPlan`).

    Attributes:
        paths: ``(N, T + 1, 2)`` int64 ``(row, col)`` of every agent at steps ``0..T``;
            once all agents stand on their goals they stay there.
        solved: ``(N,)`` bool, True where the agent's path ends on its goal.
        planner: ``"lacam"`` or ``"pibt"``: which search produced ``paths`` (a LaCAM call
            that found no solution returns its PIBT fallback, ``planner="pibt"``).
        nodes: configurations generated (LaCAM's search nodes and PIBT steps).
        attempts: LaCAM searches, or PIBT rollouts, made (each with its own
            tie-breaking draw).
    """

    paths: np.ndarray
    solved: np.ndarray
    planner: str
    nodes: int
    attempts: int

    @property
    def all_solved(self) -> bool:
        return bool(self.solved.all())

    @property
    def arrival(self) -> np.ndarray:
        """``(N,)`` int64: the first step from which each agent stays on its goal to the
        end of the plan; -1 where its path does not end on its goal."""
        on = (self.paths == self.paths[:, -1:]).all(-1) & self.solved[:, None]
        steps = on.shape[1]
        last_off = np.where((~on).any(1), steps - 1 - np.argmax(~on[:, ::-1], 1), -1)
        return np.where(self.solved, last_off + 1, -1).astype(np.int64)

    def actions(self) -> np.ndarray:
        """``(N, T)`` int64: POGEMA's action that takes each agent from ``paths[:, t]`` to
        ``paths[:, t + 1]`` (0 = wait)."""
        delta = np.diff(self.paths, axis=1)  # (N, T, 2)
        match = (delta[:, :, None, :] == np.array(ACTION_STEPS)[None, None]).all(-1)
        if not match.any(-1).all():
            raise ValueError("a path moves more than one cell in one step")
        return match.argmax(-1).astype(np.int64)


class _Problem:
    """An instance on flat cell ids ``r * W + c``: the free neighbours of every cell (in
    POGEMA's move order), each agent's distance list and start and goal cells."""

    def __init__(self, instance: MapInstance):
        obstacles = np.asarray(instance.obstacles, dtype=bool)
        self.height, self.width = h, w = obstacles.shape
        starts, goals = np.asarray(instance.starts), np.asarray(instance.goals)
        self.n = len(starts)
        self.starts = tuple(int(r) * w + int(c) for r, c in starts)
        self.goals = tuple(int(r) * w + int(c) for r, c in goals)
        dist = goal_distances(obstacles, goals)  # (N, H, W), FAR off each goal's component
        if (dist[np.arange(self.n), starts[:, 0], starts[:, 1]] >= FAR).any():
            raise ValueError(f"instance {instance.name!r}: an agent cannot reach its goal")
        self.dist = dist.reshape(self.n, -1).tolist()
        free = ~obstacles
        self.neighbours: list[tuple[int, ...]] = []
        for r in range(h):
            for c in range(w):
                cells = []
                for dr, dc in ACTION_STEPS[1:]:
                    nr, nc = r + dr, c + dc
                    if 0 <= nr < h and 0 <= nc < w and free[nr, nc]:
                        cells.append(nr * w + nc)
                self.neighbours.append(tuple(cells))

    def positions(self, configs: list[tuple[int, ...]], horizon: int) -> np.ndarray:
        """``(N, horizon + 1, 2)`` ``(row, col)`` of ``configs`` (steps ``0..len - 1``),
        the last one held to the horizon."""
        cells = np.array(configs[: horizon + 1], dtype=np.int64)  # (L, N)
        cells = np.concatenate([cells, np.repeat(cells[-1:], horizon + 1 - len(cells), 0)])
        return np.stack([cells.T // self.width, cells.T % self.width], -1)

    def remaining(self, config) -> int:
        """The largest static distance of an agent of ``config`` to its goal: a lower bound
        on the steps left to solve it."""
        dist = self.dist
        return max(dist[i][v] for i, v in enumerate(config))


class _PIBT(CorridorSwap):
    """PIBT's one-step configuration generator, with LaCAM's constraints and PIBT's swap
    operation (:class:`~ucmar.envs.pibt_swap.CorridorSwap`)."""

    def __init__(self, problem: _Problem, rng: random.Random, swap: bool = True):
        self.problem, self.rng, self.swap = problem, rng, swap
        cells = problem.height * problem.width
        self.swap_walk_limit = cells
        self.occupied_now = [-1] * cells  # agent standing on each cell, -1: none
        self.occupied_next = [-1] * cells  # agent that takes each cell next
        self.next: list[int] = []
        self.taken: list[int] = []  # cells of occupied_next set in this call

    def step(self, config: tuple[int, ...], order, constraints=()) -> tuple[int, ...] | None:
        """The next configuration from ``config``: the ``(agent, cell)`` pairs of
        ``constraints`` first, then PIBT for the other agents in ``order`` (highest
        priority first). ``None`` if the constraints conflict or an agent of ``order``
        finds no cell."""
        occupied_now, occupied_next = self.occupied_now, self.occupied_next
        for i, v in enumerate(config):
            occupied_now[v] = i
        self.next = nxt = [-1] * len(config)
        self.taken = taken = []
        ok = True
        for i, u in constraints:
            k = occupied_now[u]
            if occupied_next[u] != -1 or (k != -1 and k != i and nxt[k] == config[i]):
                ok = False  # a vertex or a swap conflict between constraints
                break
            occupied_next[u], nxt[i] = i, u
            taken.append(u)
        if ok:
            for i in order:
                if nxt[i] == -1 and not self._push(i, config):
                    ok = False
                    break
        for v in config:
            occupied_now[v] = -1
        for u in taken:
            occupied_next[u] = -1
        return tuple(nxt) if ok else None

    def _push(self, i: int, config) -> bool:
        """Find agent ``i`` a next cell (PIBT's recursive call); False if it must stay
        where it is (it then stays, and its caller tries its own next cell)."""
        occupied_now, occupied_next, nxt = self.occupied_now, self.occupied_next, self.next
        v = config[i]
        d = self.problem.dist[i]
        if d[v] == 0 and occupied_next[v] == -1:  # on its goal, nobody coming: stays
            occupied_next[v], nxt[i] = i, v
            self.taken.append(v)
            return True
        draw = self.rng.random
        # nearest first (staying has a distance of its own: a grid is bipartite); ties
        # between neighbours to an empty cell, then at random
        options = sorted([(d[u] + (0.5 if occupied_now[u] != -1 else 0.0) + 0.4 * draw(), u)
                          for u in self.problem.neighbours[v]] + [(d[v], v)])
        cells = [u for _, u in options]
        partner = self.swap_partner(i, v, cells[0]) if self.swap else -1
        if partner != -1:
            cells.reverse()  # step back along the corridor, pulling the partner behind
        for rank, u in enumerate(cells):
            if occupied_next[u] != -1:
                continue
            k = occupied_now[u]
            if k != -1 and k != i and nxt[k] == v:
                continue  # k comes to i's cell: a swap
            occupied_next[u], nxt[i] = i, u
            self.taken.append(u)
            if u == v:
                return True
            if k != -1 and nxt[k] == -1 and not self._push(k, config):
                continue  # k could not move and stays on u (its cell now): try the next
            if rank == 0 and partner != -1 and nxt[partner] == -1 and occupied_next[v] == -1:
                occupied_next[v], nxt[partner] = partner, v  # the partner follows i
                self.taken.append(v)
            return True
        occupied_next[v], nxt[i] = i, v  # nowhere to go: stays (its caller backtracks)
        self.taken.append(v)
        return False

    # --- what the swap operation (ucmar.envs.pibt_swap) reads of the grid and the step
    def neighbours(self, cell: int) -> tuple[int, ...]:
        return self.problem.neighbours[cell]

    def nearer(self, agent: int, a: int, b: int) -> bool:
        dist = self.problem.dist[agent]
        return dist[b] < dist[a]

    def goal(self, agent: int) -> int:
        return self.problem.goals[agent]

    def occupant(self, cell: int) -> int:
        return self.occupied_now[cell]

    def decided(self, agent: int) -> bool:
        return self.next[agent] != -1


def _initial_priorities(problem: _Problem) -> list[float]:
    """Fractional priorities in [0, 1): the farther from its goal, the higher."""
    far = [problem.dist[i][v] for i, v in enumerate(problem.starts)]
    top = max(far) + 1
    return [d / top for d in far]


def _next_priorities(problem: _Problem, priorities: list[float], config) -> list[float]:
    """PIBT's dynamic priorities: +1 off the goal, back to the fractional part on it."""
    goals = problem.goals
    return [p + 1.0 if config[i] != goals[i] else p - int(p)
            for i, p in enumerate(priorities)]


def _order(priorities: list[float]) -> list[int]:
    return sorted(range(len(priorities)), key=lambda i: -priorities[i])


def _check(horizon: int, attempts: int, following: bool) -> None:
    if horizon < 1 or attempts < 1:
        raise ValueError(f"horizon={horizon!r} and attempts={attempts!r} must be >= 1")
    if not following:
        raise ValueError("following=False is not valid for PIBT or LaCAM: their pushes are "
                         "following moves; they plan for collision_system='soft'")


def _rollout(problem: _Problem, horizon: int, rng: random.Random, swap: bool = True
             ) -> list[tuple[int, ...]]:
    """One PIBT run from the starts: the configurations until all agents stand on their
    goals or the horizon."""
    pibt = _PIBT(problem, rng, swap)
    config, goals = problem.starts, problem.goals
    priorities = _initial_priorities(problem)
    configs = [config]
    for _ in range(horizon):
        if config == goals:
            break
        config = pibt.step(config, _order(priorities))
        priorities = _next_priorities(problem, priorities, config)
        configs.append(config)
    return configs


def _best_rollout(problem: _Problem, horizon: int, seed: int, attempts: int, swap: bool = True
                  ) -> tuple[list[tuple[int, ...]], int]:
    """The best of ``attempts`` PIBT rollouts (seeded ``seed``, ``seed + 1``, ...): solved
    first, then the most agents on their goals at the end, then the earliest end; and the
    number of steps generated."""
    best, best_key, steps = None, None, 0
    for a in range(attempts):
        configs = _rollout(problem, horizon, random.Random(seed + a), swap)
        steps += len(configs) - 1
        last = configs[-1]
        on_goal = sum(v == g for v, g in zip(last, problem.goals))
        key = (on_goal, -len(configs))
        if best_key is None or key > best_key:
            best, best_key = configs, key
        if on_goal == problem.n:
            return best, steps  # a solved rollout: more draws only shorten it, if at all
    return best, steps


def _plan(problem: _Problem, configs, horizon: int, planner: str, nodes: int,
          attempts: int) -> SearchPlan:
    paths = problem.positions(configs, horizon)
    solved = np.array([v == g for v, g in zip(configs[-1], problem.goals)], dtype=bool)
    return SearchPlan(paths, solved, planner, nodes, attempts)


def plan_pibt(instance: MapInstance, horizon: int, seed: int = 0, attempts: int = 1,
              following: bool = True, swap: bool = True) -> SearchPlan:
    """Plan every agent of ``instance`` by PIBT (Okumura et al. 2022), one step at a time
    for at most ``horizon`` steps.

    ``attempts`` rollouts differ in their random tie-breaking (drawn from ``seed``,
    ``seed + 1``, ...); the first that solves the instance is returned, else the one with
    the most agents on their goals at the end. Deterministic in ``seed``.
    ``following=False`` is refused (see the module docstring).
    """
    _check(horizon, attempts, following)
    problem = _Problem(instance)
    configs, steps = _best_rollout(problem, horizon, seed, attempts, swap)
    return _plan(problem, configs, horizon, "pibt", steps, attempts)


class _Node:
    """A LaCAM search node: a configuration, the step it is reached at, its parent, its
    agents' priorities and order, and its queue of constraint sets still to try."""

    __slots__ = ("config", "depth", "parent", "priorities", "order", "constraints")

    def __init__(self, config, depth, parent, priorities):
        self.config, self.depth, self.parent = config, depth, parent
        self.priorities = priorities
        self.order = _order(priorities)
        self.constraints = deque([()])


def plan_lacam(instance: MapInstance, horizon: int, seed: int = 0, attempts: int = 4,
               following: bool = True, max_nodes: int = 5_000,
               time_limit: float | None = None, swap: bool = True) -> SearchPlan:
    """Plan every agent of ``instance`` within ``horizon`` steps by LaCAM (Okumura 2023)
    with PIBT as its configuration generator.

    A search stops at the first configuration with every agent on its goal (LaCAM, not
    the anytime LaCAM*: the plan is feasible, not optimal) or after ``max_nodes``
    configurations generated; up to ``attempts`` searches are made, each with its own
    tie-breaking (seeded ``seed``, ``seed + 1``, ...: a search that has wandered restarts
    rather than digs on). If none succeeds (or ``time_limit`` seconds have passed, if set:
    the plan then depends on the machine's speed), it returns the best of ``attempts``
    PIBT rollouts instead (:func:`plan_pibt`), ``planner="pibt"``, with ``solved`` saying
    which agents that plan brings home. Without ``time_limit`` the plan is a function of
    the arguments. ``following=False`` is refused (see the module docstring).
    """
    _check(horizon, attempts, following)
    if max_nodes < 1:
        raise ValueError(f"max_nodes={max_nodes!r} must be >= 1")
    problem = _Problem(instance)
    deadline = None if time_limit is None else time.perf_counter() + time_limit
    generated = 0
    for attempt in range(attempts):
        goal_node, nodes = _search(problem, horizon, random.Random(seed + attempt),
                                   max_nodes, deadline, swap)
        generated += nodes
        if goal_node is not None:
            configs = []
            while goal_node is not None:
                configs.append(goal_node.config)
                goal_node = goal_node.parent
            return _plan(problem, configs[::-1], horizon, "lacam", generated, attempt + 1)
        if deadline is not None and time.perf_counter() > deadline:
            break
    configs, steps = _best_rollout(problem, horizon, seed, attempts, swap)
    return _plan(problem, configs, horizon, "pibt", generated + steps, attempts)


def _search(problem: _Problem, horizon: int, rng: random.Random, max_nodes: int,
            deadline: float | None, swap: bool) -> tuple[_Node | None, int]:
    """LaCAM's depth-first search; returns the goal node (or None) and the number of
    configurations generated."""
    goals, neighbours = problem.goals, problem.neighbours
    root = _Node(problem.starts, 0, None, _initial_priorities(problem))
    if root.config == goals:
        return root, 0
    pibt = _PIBT(problem, rng, swap)
    explored = {root.config: root}
    stack = [root]
    generated = 0
    while stack and generated < max_nodes:
        node = stack[-1]
        if node.depth >= horizon or not node.constraints:
            stack.pop()
            continue
        constraints = node.constraints.popleft()
        depth = len(constraints)
        if depth < problem.n:  # the next agent's moves, as constraints of the children
            i = node.order[depth]
            v = node.config[i]
            cells = [*neighbours[v], v]
            rng.shuffle(cells)
            node.constraints.extend((*constraints, (i, u)) for u in cells)
        generated += 1
        if deadline is not None and generated % 64 == 0 and time.perf_counter() > deadline:
            break
        config = pibt.step(node.config, node.order, constraints)
        if config is None:
            continue
        known = explored.get(config)
        if known is not None:
            if node.depth + 1 < known.depth:  # a shorter way there: take it
                known.depth, known.parent = node.depth + 1, node
            stack.append(known)
            continue
        if node.depth + 1 + problem.remaining(config) > horizon:
            continue  # some agent cannot reach its goal in the steps left
        child = _Node(config, node.depth + 1, node,
                      _next_priorities(problem, node.priorities, config))
        if config == goals:
            return child, generated
        explored[config] = child
        stack.append(child)
    return None, generated
