"""A collision shield for a learned policy: PIBT over the policy's own preferences.

CS-PIBT (Veerapaneni, Wang, Ren, Andreychuk, Li & Sycara 2024, "Improving learnt local
MAPF policies with heuristic search", ICAPS) runs one step of PIBT (Okumura et al.; see
:mod:`ucmar.envs.lacam`) in which each agent ranks its five actions by its policy rather
than by the distance to its goal: first the action the policy chose (sampled or greedy),
then the others in decreasing probability. Agents are taken in decreasing priority; an
agent takes the first cell of its ranking that is free (not a wall, not taken for the next
step, not a swap with the agent standing there); an agent standing on that cell inherits
the priority and must move first, recursively, and if it cannot move anywhere its pusher
tries its next cell (backtracking). The joint step it returns never makes two agents share
a cell nor swap cells, the two conflicts POGEMA's ``soft`` rules refuse; moving into a cell
its occupant leaves (following, rotating along a cycle of three or more) is allowed, as
``soft`` allows it. Where the policy's own actions already contain neither conflict, they
come back unchanged.

Priorities are PIBT's: an agent's grows by one at each step it stands off its goal and
drops back to its fractional part on it (arrived agents yield); the fractional part, fixed
at an episode's first step, orders agents by their start-to-goal Manhattan distance
(farther first). Only the order matters, which is that of the pair (steps off the goal,
start distance): each agent knows both of its own.

What it reads is local to each agent but for the inheritance: its own position, goal and
the walls around it (from its own view), and, for the agents it pushes, theirs. The
recursion may run along a chain of agents, so one call over the whole instance
(:func:`shield_actions`, ``eval.shield=pibt``) is centralised: a shield at execution,
beyond the paper and beyond the POGEMA benchmark's decentralised rows.

The local variant (:func:`local_shield_actions`, ``eval.shield=pibt_local``; beyond the
paper) lets each agent run the same PIBT step over the agents in its own view only (within
``radius`` of it in both coordinates, itself included) and keep its own action of that
step. What it uses of its neighbours is what one round of messages within the view
carries: each one's priority (that pair) and its ranked actions with the walls left out
(their positions it sees). Two neighbours' steps need not agree, since each one sees
agents the other does not; a conflict left between them is resolved by the env's collision
rule, as for an unshielded policy.

With ``guidance`` (``eval.shield=pibt_swap``, ``pibt_local_swap``) the PIBT step has the
planners' swap operation (Okumura 2023): where pushing the agent in the way ahead would
only drive it deeper into a corridor it must come back out of, the pusher steps back and
pulls it along instead. Whether a move takes an agent nearer its goal is read from that
agent's guidance channels, the walls from the views (:mod:`ucmar.envs.shield_swap`).

numpy and the standard library only.
"""

from __future__ import annotations

import numpy as np

from ucmar.envs.moves import ACTION_STEPS
from ucmar.envs.shield_swap import SwapView, step_action, swap_order

__all__ = ["ShieldPriorities", "action_preferences", "initial_priorities",
           "local_shield_actions", "next_priorities", "shield_actions", "shield_step",
           "walls_around"]


def action_preferences(chosen: np.ndarray, logits: np.ndarray) -> np.ndarray:
    """``(..., 5)`` int64: each agent's actions ranked, the one it chose (``chosen``,
    ``(...)``) first, then the others by decreasing logit (ties: the lower action)."""
    chosen = np.asarray(chosen, dtype=np.int64)
    logits = np.asarray(logits, dtype=np.float64)
    score = np.where(np.arange(logits.shape[-1]) == chosen[..., None], np.inf, logits)
    return np.argsort(-score, axis=-1, kind="stable")


def initial_priorities(positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``(B, N)`` float64 in [0, 1): the start-to-goal Manhattan distance over one plus the
    largest of its instance (the farther, the higher)."""
    distance = np.abs(np.asarray(positions) - np.asarray(goals)).sum(-1).astype(np.float64)
    return distance / (distance.max(-1, keepdims=True) + 1.0)


def next_priorities(priorities: np.ndarray, positions: np.ndarray,
                    goals: np.ndarray) -> np.ndarray:
    """PIBT's dynamic priorities: +1 for an agent off its goal, back to the fractional part
    on it."""
    on_goal = (np.asarray(positions) == np.asarray(goals)).all(-1)
    return np.where(on_goal, priorities - np.floor(priorities), priorities + 1.0)


class ShieldPriorities:
    """PIBT's priorities of ``B`` instances carried from one shielded step to the next."""

    def __init__(self) -> None:
        self.priorities: np.ndarray | None = None  # (B, N)
        self.fractions: np.ndarray | None = None  # (B, N): each episode's tie-breaks

    def advance(self, positions: np.ndarray, goals: np.ndarray,
                first: np.ndarray) -> np.ndarray:
        """``(B, N)``: the priorities of this step, ``positions`` and ``goals`` ``(B, N, 2)``;
        ``first`` ``(B,)`` True where an episode starts (its fractions drawn afresh; all of
        them at the first call or when ``B`` or ``N`` changes)."""
        positions, goals = np.asarray(positions), np.asarray(goals)
        first = np.asarray(first, dtype=bool)
        if self.priorities is None or self.priorities.shape != positions.shape[:2]:
            first = np.ones(positions.shape[0], dtype=bool)
            self.fractions = np.zeros(positions.shape[:2])
            self.priorities = np.zeros(positions.shape[:2])
        if first.any():
            self.fractions[first] = initial_priorities(positions[first], goals[first])
            self.priorities[first] = self.fractions[first]
        self.priorities = next_priorities(self.priorities, positions, goals)
        return self.priorities


def walls_around(obstacles: np.ndarray) -> np.ndarray:
    """``(..., 5)`` bool: where each action takes the agent into a wall (or off the map,
    which POGEMA's views draw as walls), read from its ``(..., S, S)`` obstacles view
    centred on it; never for action 0 (waiting)."""
    r = obstacles.shape[-1] // 2
    walls = np.stack([obstacles[..., r + dr, r + dc] > 0.5 for dr, dc in ACTION_STEPS], -1)
    walls[..., 0] = False
    return walls


def shield_actions(positions: np.ndarray, active: np.ndarray, walls: np.ndarray,
                   preferences: np.ndarray, priorities: np.ndarray,
                   swap: list[SwapView] | None = None) -> np.ndarray:
    """One shielded joint step of every instance.

    Args:
        positions: ``(B, N, 2)`` ``(row, col)`` of every agent.
        active: ``(B, N)`` bool; an inactive agent occupies nothing and waits.
        walls: ``(B, N, 5)`` bool, True where action ``a`` would take the agent into a wall
            or off the map (action 0, waiting, is never one).
        preferences: ``(B, N, 5)`` each agent's actions, most preferred first
            (:func:`action_preferences`).
        priorities: ``(B, N)`` higher first (:func:`next_priorities`).
        swap: one :class:`~ucmar.envs.shield_swap.SwapView` per instance: PIBT's swap
            operation, read from the views (None: plain PIBT). With it a step free of
            conflicts may change, where two agents must pass each other in a corridor.

    Returns:
        ``(B, N)`` int64 actions with no vertex and no swap conflict among active agents.
    """
    positions = np.asarray(positions, dtype=np.int64)
    actions = np.zeros(positions.shape[:2], dtype=np.int64)
    for e in range(len(positions)):
        cells, options, order = _instance(positions[e], active[e], walls[e], preferences[e],
                                          priorities[e])
        for i, a in _pibt_step(cells, options, order,
                               swap=None if swap is None else swap[e]).items():
            actions[e, i] = a
    return actions


def local_shield_actions(positions: np.ndarray, active: np.ndarray, walls: np.ndarray,
                         preferences: np.ndarray, priorities: np.ndarray,
                         radius: int, swap: list[SwapView] | None = None) -> np.ndarray:
    """One joint step of every instance in which each active agent takes its own action
    of the PIBT step (:func:`shield_actions`) over the active agents within ``radius`` of
    it in both coordinates (its view); arguments as :func:`shield_actions`. Conflicts
    between two agents' steps may remain (module docstring).

    An agent whose view holds no conflict among its agents' first free options (and, with
    ``swap``, no agent whose first option calls for the swap operation over the instance)
    takes its own: PIBT leaves such a step unchanged. The others run PIBT over their view
    until their own action is fixed."""
    positions = np.asarray(positions, dtype=np.int64)
    actions = np.zeros(positions.shape[:2], dtype=np.int64)
    steps = np.asarray(ACTION_STEPS, dtype=np.int64)
    for e in range(len(positions)):
        cells, options, order = _instance(positions[e], active[e], walls[e], preferences[e],
                                          priorities[e])
        on = np.asarray(active[e], dtype=bool)
        row, col = positions[e, :, 0], positions[e, :, 1]
        near = (np.abs(row[:, None] - row[None]) <= radius) & (
            np.abs(col[:, None] - col[None]) <= radius) & on[None] & on[:, None]
        first = np.array([o[0] for o in options], dtype=np.int64)
        after = positions[e] + steps[first]  # (N, 2): where each agent's first option goes
        here, there = _cell_ids(positions[e]), _cell_ids(after)  # (N,) one number per cell
        same = there[:, None] == there[None]  # two agents into one cell
        swapping = (there[:, None] == here[None]) & (here[:, None] == there[None])
        conflict = (same | swapping) & ~np.eye(len(on), dtype=bool)
        # an agent whose view holds a conflicting pair: near @ conflict @ near, counted in
        # float32 (exact for counts below 2**24), so that the product runs in BLAS
        seen_conflicts = near.astype(np.float32) @ conflict.astype(np.float32)
        troubled = ((seen_conflicts > 0) & near).any(-1)
        if swap is not None:  # ... or an agent that would pull another rather than push it
            view = swap[e].bind({cells[j]: j for j in order}, {})
            pulls = np.zeros(len(on), dtype=bool)
            for j, (r, c) in enumerate(after.tolist()):
                if on[j] and (r, c) != cells[j]:
                    pulls[j] = view.swap_partner(j, cells[j], (r, c)) != -1
            troubled |= (near & pulls[None]).any(-1)
        actions[e] = np.where(on, first, 0)
        seen = near.tolist()  # Python rows: read once per agent below, not element by element
        for i in np.flatnonzero(on & troubled).tolist():
            view = [j for j in order if seen[i][j]]
            actions[e, i] = _pibt_step(cells, options, view, until=i,
                                       swap=None if swap is None else swap[e])[i]
    return actions


def _cell_ids(cells: np.ndarray) -> np.ndarray:
    """``(N,)`` int64: one number per ``(row, col)`` of ``cells`` ``(N, 2)``, distinct for
    distinct cells (rows and columns within +-2**20)."""
    return (cells[:, 0] + 2**20) * 2**21 + (cells[:, 1] + 2**20)


def _instance(positions, active, walls, preferences, priorities):
    """One instance as :func:`_pibt_step` takes it: the cells, each agent's options (its
    ranking without the walls) and the active agents by decreasing priority."""
    cells = [(int(r), int(c)) for r, c in np.asarray(positions).tolist()]
    walls = np.asarray(walls, dtype=bool).tolist()
    options = [[a for a in ranking if not walls[i][a]]
               for i, ranking in enumerate(np.asarray(preferences).tolist())]
    priorities = np.asarray(priorities).tolist()
    order = sorted(np.flatnonzero(np.asarray(active, dtype=bool)).tolist(),
                   key=lambda j: -priorities[j])
    return cells, options, order


def _pibt_step(cells: list[tuple[int, int]], options: list[list[int]], order: list[int],
               until: int | None = None, swap: SwapView | None = None) -> dict[int, int]:
    """PIBT's step over the agents of ``order`` (highest priority first): agent -> action.
    ``until``: stop once that agent's action is fixed (every agent a top-level call has
    reached keeps its action). ``swap``: with PIBT's swap operation, read from the views
    (:mod:`ucmar.envs.shield_swap`)."""
    occupant = {cells[i]: i for i in order}  # cell -> the agent standing on it now
    taken: dict[tuple[int, int], int] = {}  # cell -> the agent that stands on it next
    chosen: dict[int, int] = {}  # agent -> its action
    if swap is not None:
        swap.bind(occupant, chosen)

    def push(i: int) -> bool:
        """Give agent ``i`` its first free option (PIBT's recursive call); False if it
        must stay where it is (it then stays; its pusher tries its next cell)."""
        v = cells[i]
        ranking, partner = options[i], -1
        if swap is not None and ranking:
            dr, dc = ACTION_STEPS[ranking[0]]
            partner = swap.swap_partner(i, v, (v[0] + dr, v[1] + dc))
            if partner != -1:
                ranking = swap_order(ranking)  # step back, pulling the partner behind
        for rank, a in enumerate(ranking):
            dr, dc = ACTION_STEPS[a]
            u = (v[0] + dr, v[1] + dc)
            if u in taken:
                continue
            k = occupant.get(u, -1)
            if k != -1 and k != i and k in chosen and taken_cell(k) == v:
                continue  # k comes to i's cell: a swap
            taken[u], chosen[i] = i, a
            if u == v:
                return True
            if k == -1 or k in chosen or push(k):
                if rank == 0 and partner != -1 and partner not in chosen and v not in taken:
                    taken[v], chosen[partner] = partner, step_action(cells[partner], v)
                return True
            # k could not move and stays on u (push wrote it there): try the next option
        taken[v], chosen[i] = i, 0
        return False

    def taken_cell(k: int) -> tuple[int, int]:
        dr, dc = ACTION_STEPS[chosen[k]]
        return cells[k][0] + dr, cells[k][1] + dc

    for i in order:
        if i not in chosen:
            push(i)
        if until is not None and until in chosen:
            break
    return chosen


def shield_step(priorities: ShieldPriorities, action: np.ndarray, logits: np.ndarray,
                obstacles: np.ndarray, positions: np.ndarray, goals: np.ndarray,
                active: np.ndarray, first: np.ndarray, *, local: bool = False,
                guidance: np.ndarray | None = None) -> np.ndarray:
    """``(B, N)``: the policy's ``action`` ``(B, N)`` shielded, its ``logits`` ``(B, N, 5)``
    ranking the rest, the walls read from the ``(B, N, S, S)`` ``obstacles`` views;
    ``priorities`` advanced by one step (``first`` ``(B,)``: where an episode starts).
    ``local``: each agent's PIBT step over the agents in its view (:func:`local_shield_actions`,
    the view's radius ``S // 2``) instead of one over the instance. ``guidance``: the
    ``(B, N, 4, S, S)`` guidance channels of the views (``env.observation=guided``), for
    PIBT's swap operation (:mod:`ucmar.envs.shield_swap`); None: plain PIBT."""
    arguments = (positions, active, walls_around(obstacles), action_preferences(action, logits),
                 priorities.advance(positions, goals, first))
    swap = None if guidance is None else [
        SwapView(p, o, g, t) for p, o, g, t in zip(positions, obstacles, guidance, goals)]
    if local:
        return local_shield_actions(*arguments, radius=np.shape(obstacles)[-1] // 2, swap=swap)
    return shield_actions(*arguments, swap=swap)
