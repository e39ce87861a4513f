"""The guidance channels of ``env.observation=guided`` (as in DHC and DCC; not in the paper),
and the priority bits of ``guided_priority`` (beyond the paper).

Channel ``m`` for the moves ``m`` = up, down, left, right is 1 at a cell when that move,
made from that cell, enters a free cell nearer to the agent's own goal by the shortest path
on the static map (other agents ignored), else 0 (also off the map and on walls).

Priority bits (``guided_priority``): PIBT and LaCAM (:mod:`ucmar.envs.lacam`) order the
agents by a priority whose integer part is the number of steps an agent has been off its
goal and whose fractional part grows with its start-to-goal distance. An agent knows both
of its own; :func:`priority_bits` writes them as thresholds (``steps off >= k`` for ``k``
in :data:`~ucmar.config.PRIORITY_OFF_GOAL_STEPS`, ``start distance >= d`` for ``d`` in
:data:`~ucmar.config.PRIORITY_START_DISTANCES`), which the env sets as constant planes
of the agent's view. Its neighbours learn them only from its messages.

numpy only: ucmar's env (:mod:`ucmar.envs.pogema`) builds its views from these grids, and
:class:`ucmar.integrations.pogema.PogemaAgent` builds the same views from POGEMA's ``MAPF``
observations.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ucmar.config import OBSERVATION_CHANNELS, PRIORITY_OFF_GOAL_STEPS, PRIORITY_START_DISTANCES
from ucmar.envs.maps import bfs_distances
from ucmar.envs.moves import MOVES

GUIDANCE_CHANNELS = OBSERVATION_CHANNELS["guided"] - OBSERVATION_CHANNELS["pogema"]
# where they sit in a view's channels (after POGEMA's three), for readers of the views
GUIDANCE_SLICE = slice(OBSERVATION_CHANNELS["pogema"], OBSERVATION_CHANNELS["guided"])
PRIORITY_CHANNELS = OBSERVATION_CHANNELS["guided_priority"] - OBSERVATION_CHANNELS["guided"]
FAR = 10**6  # the distance of walls and of cells that cannot reach the goal
_STEPS = MOVES[1:]  # (4, 2): up, down, left, right


def goal_distances(obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``(N, H, W)`` int64 shortest-path moves from every cell to each of the ``N`` goals
    ``(N, 2)`` on the grid ``obstacles`` ``(H, W)`` (nonzero = wall); :data:`FAR` on walls
    and where the goal cannot be reached."""
    return bfs_distances(np.asarray(obstacles) > 0, goals, unreachable=FAR).astype(np.int64)


def guidance(dist: np.ndarray) -> np.ndarray:
    """``(N, H, W, 4)`` float32 from shortest-path distances ``(N, H, W)`` (:data:`FAR` on
    walls): 1 where the move up/down/left/right from that cell enters a cell nearer to the
    goal. Cells beyond the array's edge count as unreachable."""
    out = np.zeros((*dist.shape, GUIDANCE_CHANNELS), dtype=np.float32)
    padded = np.pad(dist, ((0, 0), (1, 1), (1, 1)), constant_values=FAR)
    h, w = dist.shape[1:]
    for m, (dr, dc) in enumerate(_STEPS):
        neighbour = padded[:, 1 + dr: 1 + dr + h, 1 + dc: 1 + dc + w]
        out[..., m] = (dist < FAR) & (neighbour < dist)
    return out


def guidance_views(guide: np.ndarray, positions: np.ndarray, obs_radius: int) -> np.ndarray:
    """``(N, 4, S, S)``: agent ``i``'s ``S = 2R + 1`` window of its own grid ``guide[i]``
    ``(N, H, W, 4)``, centred on ``positions[i]`` ``(N, 2)``. The grids are padded by at
    least ``R`` cells (POGEMA's padded coordinates), so every window lies inside them."""
    s = 2 * obs_radius + 1
    windows = sliding_window_view(guide, (s, s), axis=(1, 2))  # (N, H', W', 4, S, S)
    x, y = positions[:, 0] - obs_radius, positions[:, 1] - obs_radius
    return windows[np.arange(len(positions)), x, y]


def next_off_goal_steps(off_goal: np.ndarray, on_goal: np.ndarray) -> np.ndarray:
    """The steps each agent has been off its goal after a step: ``off_goal + 1`` where it
    is off its goal now (``on_goal`` bool, the same shape), else 0, as PIBT's priority
    grows by one off the goal and drops back on it."""
    return np.where(on_goal, 0, off_goal + 1)


def priority_bits(off_goal: np.ndarray, start_distance: np.ndarray) -> np.ndarray:
    """``(..., K)`` float32, ``K`` = :data:`PRIORITY_CHANNELS`: for int arrays ``off_goal``
    (steps off the goal) and ``start_distance`` (shortest-path moves from the episode's
    start to the goal) of one shape, 1 where ``off_goal >= k`` for each ``k`` of
    :data:`~ucmar.config.PRIORITY_OFF_GOAL_STEPS`, then where ``start_distance >= d`` for
    each ``d`` of :data:`~ucmar.config.PRIORITY_START_DISTANCES`."""
    steps = np.asarray(off_goal)[..., None] >= np.asarray(PRIORITY_OFF_GOAL_STEPS)
    far = np.asarray(start_distance)[..., None] >= np.asarray(PRIORITY_START_DISTANCES)
    return np.concatenate([steps, far], axis=-1).astype(np.float32)
