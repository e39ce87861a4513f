"""Information-limited A*: a planner that knows what the policy knows, and nothing more.

POGEMA's ``AStarAgent`` (:class:`ucmar.evaluation.AStarPolicy`) plans to the true goal
coordinates on every obstacle it has seen so far (a memory of the map). The policy sees
less: one ``(3, 2R+1, 2R+1)`` observation per step, whose goal channel holds the goal
*clipped onto the view's border* when it lies outside, and (without a recurrent core) no
memory. :class:`ViewAStarPolicy` plans on exactly that: each step, alone,

1. the target is the goal channel's cell ``g`` of the view (the goal, or its projection
   onto the border);
2. if the agent's cell (the view's centre ``c``) reaches ``g`` through free cells of the
   view's obstacle channel, it takes the first step of a shortest such path;
3. otherwise it heads for the cell of the view, reachable from ``c``, that is nearest to
   ``g`` in Manhattan distance (ties: the one nearer to ``c``, then the first in row-major
   order), along a shortest path; if that cell is ``c`` it waits.

Cells outside the view are unknown and never planned through; a target on an obstacle is
approached but never entered. Other agents are ignored, as POGEMA's A* ignores them, so
the two references differ only in the goal's clipping and the memory; neither learns.
The plan is deterministic (POGEMA's random step when blocked needs memory of the last
cell), so two such agents that meet head-on stay blocked forever. ``explore=p`` replaces
each action, with probability ``p``, by a uniformly random one (a memoryless way to break
such blocks, as a sampled policy does). Ties between equally short first steps go to the
first of up, down, left, right.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ucmar import keys
from ucmar.envs.moves import MOVES

_INF = np.iinfo(np.int32).max


def window_distances(free: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Shortest 4-connected path lengths inside each window, from one source cell each.

    Args:
        free: ``(M, S, S)`` bool, True where a cell can be entered.
        sources: ``(M, 2)`` int (row, col); the source itself need not be free (a path
            may start there, e.g. from a clipped goal lying on a wall).

    Returns:
        ``(M, S, S)`` int32, ``_INF`` where unreachable (and on obstacles other than the
        source). All windows are dilated together, one distance level per iteration.
    """
    m, s, _ = free.shape
    dist = np.full((m, s, s), _INF, dtype=np.int32)
    rows = np.arange(m)
    dist[rows, sources[:, 0], sources[:, 1]] = 0
    frontier = np.zeros((m, s, s), dtype=bool)
    frontier[rows, sources[:, 0], sources[:, 1]] = True
    level = 0
    while frontier.any():
        level += 1
        grown = np.zeros_like(frontier)
        grown[:, 1:, :] |= frontier[:, :-1, :]
        grown[:, :-1, :] |= frontier[:, 1:, :]
        grown[:, :, 1:] |= frontier[:, :, :-1]
        grown[:, :, :-1] |= frontier[:, :, 1:]
        frontier = grown & free & (dist == _INF)
        dist[frontier] = level
    return dist


def first_steps(free: np.ndarray, dist_to_target: np.ndarray) -> np.ndarray:
    """``(M,)`` actions: from the centre, the first move (1-4) onto a free neighbour one
    step nearer the target of ``dist_to_target``; 0 where there is none."""
    m, s, _ = free.shape
    c = s // 2
    here = dist_to_target[:, c, c].astype(np.int64)
    actions = np.zeros(m, dtype=np.int64)
    for a in range(4, 0, -1):  # the first of up, down, left, right wins: assign it last
        r, col = c + MOVES[a, 0], c + MOVES[a, 1]
        nearer = free[:, r, col] & (dist_to_target[:, r, col].astype(np.int64) == here - 1)
        actions[nearer & (here != _INF) & (here > 0)] = a
    return actions


def view_plan(observation: np.ndarray) -> np.ndarray:
    """Actions ``(M,)`` of the information-limited planner for ``(M, 3, S, S)`` views."""
    m, _, s, _ = observation.shape
    c = s // 2
    free = observation[:, 0] == 0
    goal_flat = observation[:, 2].reshape(m, -1).argmax(-1)
    goal = np.stack([goal_flat // s, goal_flat % s], -1)
    to_goal = window_distances(free, goal)
    actions = first_steps(free, to_goal)
    stuck = to_goal[:, c, c] == _INF
    if stuck.any():  # the target is cut off inside the view: its nearest reachable cell
        idx = np.flatnonzero(stuck)
        from_centre = window_distances(free[idx], np.full((len(idx), 2), c))
        rr, cc = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
        manhattan = (np.abs(rr[None] - goal[idx, 0, None, None])
                     + np.abs(cc[None] - goal[idx, 1, None, None])).astype(np.int64)
        # rank: Manhattan distance to the target, then path length from the centre
        score = np.where(from_centre < _INF, manhattan * (s * s + 1) + from_centre, _INF)
        best = score.reshape(len(idx), -1).argmin(-1)
        target = np.stack([best // s, best % s], -1)
        actions[idx] = first_steps(free[idx], window_distances(free[idx], target))
    return actions


class ViewAStarPolicy(TensorDictModuleBase):
    """Reference: :func:`view_plan` for every active agent (see the module docstring).

    Keys: in ``("agents", "observation")`` ``(*B, N, 3, S, S)`` and ``("agents",
    "active")`` ``(*B, N)``; out ``("agents", "action")`` ``(*B, N)``.
    """

    def __init__(self, explore: float = 0.0, seed: int = 0):
        super().__init__()
        if not 0.0 <= explore <= 1.0:
            raise ValueError(f"explore={explore!r} is not valid; expected a number in [0, 1]")
        self.in_keys = [keys.OBSERVATION, keys.ACTIVE]
        self.out_keys = [keys.ACTION]
        self.explore = explore
        self._rng = np.random.default_rng(seed)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        active = td.get(keys.ACTIVE)
        obs = td.get(keys.OBSERVATION)
        flat = obs.reshape(-1, *obs.shape[-3:]).cpu().numpy()
        plan = view_plan(flat)
        if self.explore > 0:
            random = self._rng.random(plan.shape) < self.explore
            plan = np.where(random, self._rng.integers(0, 5, plan.shape), plan)
        actions = torch.from_numpy(plan).reshape(active.shape)
        td.set(keys.ACTION, torch.where(active.cpu(), actions, 0).to(active.device))
        return td
