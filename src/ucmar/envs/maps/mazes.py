"""The ``mazes`` family: corridor mazes with dead ends and a few loops (PRIMAL-style MAPF mazes).

``generate_maze(num_agents, seed, size=17, *, corridor_width=1, wall_removal=0.2)``

Construction (all draws from ``numpy.random.default_rng(seed)``):

1. Lattice. With ``w = corridor_width`` the map is tiled by ``w x w`` "rooms" at pitch
   ``w + 1``: room ``(i, j)`` covers rows ``i(w+1) .. i(w+1)+w-1`` and the same columns,
   and the one-cell lines between rooms are walls. There is no outer wall ring (POGEMA
   surrounds every map with obstacles anyway), so a side ``s`` holds ``(s + 1) // (w + 1)``
   rooms; leftover rows/columns (when ``(s + 1) % (w + 1) != 0``, e.g. an even side with
   ``w = 1``) are filled with walls at the bottom/right. Odd sides fit ``w = 1`` exactly.
2. Perfect maze: a randomized depth-first search (recursive backtracker, iterative) from
   a random room carves a spanning tree of passages (``w`` cells wide) between adjacent
   rooms. The result is connected, has dead ends and no cycles.
3. Loops: of the walls between adjacent rooms that are still closed (``(R-1)(C-1)`` of them
   for ``R x C`` rooms), a fraction ``wall_removal`` (rounded) is opened, chosen uniformly.
   ``wall_removal=0`` keeps the perfect maze, ``1`` opens them all (a grid of pillars).
4. Starts/goals: :func:`ucmar.envs.maps.common.sample_starts_goals` over all free cells
   (all ``2N`` cells distinct; the maze is one component).

Invariants: the free cells are 4-connected; the cells at lattice corners (row and column
both ``= w mod (w+1)``) are always walls, so with ``corridor_width=1`` no 2x2 block is
free, whatever ``wall_removal``: every corridor is one cell wide.

Options: ``size`` (side ``>= 2w + 1`` or a ``(height, width)`` pair; default 17),
``corridor_width`` (int ``>= 1``, default 1), ``wall_removal`` (in ``[0, 1]``, default 0.2).
"""

from __future__ import annotations

import numpy as np

from .common import MapInstance, check_float, check_int, check_seed, check_size, sample_starts_goals

__all__ = ["generate_maze", "DEFAULT_SIZE", "DEFAULT_WALL_REMOVAL"]

DEFAULT_SIZE = 17
DEFAULT_WALL_REMOVAL = 0.2


def maze_obstacles(height: int, width: int, corridor_width: int, wall_removal: float,
                   rng: np.random.Generator) -> np.ndarray:
    """The obstacle map of a maze (steps 1-3 of the module docstring)."""
    w = corridor_width
    pitch = w + 1
    n_r, n_c = (height + 1) // pitch, (width + 1) // pitch
    obs = np.ones((height, width), dtype=bool)
    for i in range(n_r):
        for j in range(n_c):
            obs[i * pitch:i * pitch + w, j * pitch:j * pitch + w] = False

    def open_wall(a: tuple[int, int], b: tuple[int, int]):
        (i, j), (k, m) = sorted((a, b))
        if i == k:  # horizontal neighbours: the wall column right of room (i, j)
            col = j * pitch + w
            obs[i * pitch:i * pitch + w, col] = False
        else:  # vertical neighbours: the wall row below room (i, j)
            row = i * pitch + w
            obs[row, j * pitch:j * pitch + w] = False

    carved: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    visited = np.zeros((n_r, n_c), dtype=bool)
    start = (int(rng.integers(n_r)), int(rng.integers(n_c)))
    visited[start] = True
    stack = [start]
    while stack:
        i, j = stack[-1]
        nbrs = [(i + di, j + dj) for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1))
                if 0 <= i + di < n_r and 0 <= j + dj < n_c and not visited[i + di, j + dj]]
        if not nbrs:
            stack.pop()
            continue
        nxt = nbrs[int(rng.integers(len(nbrs)))]
        visited[nxt] = True
        open_wall((i, j), nxt)
        carved.add(tuple(sorted(((i, j), nxt))))
        stack.append(nxt)

    closed = [((i, j), (i + di, j + dj)) for i in range(n_r) for j in range(n_c)
              for di, dj in ((0, 1), (1, 0))
              if i + di < n_r and j + dj < n_c and ((i, j), (i + di, j + dj)) not in carved]
    k = int(round(wall_removal * len(closed)))
    if k:
        for idx in rng.choice(len(closed), size=k, replace=False):
            open_wall(*closed[int(idx)])
    return obs


def generate_maze(num_agents: int, seed: int, size=None, *, corridor_width: int = 1,
                  wall_removal: float = DEFAULT_WALL_REMOVAL) -> MapInstance:
    """A maze of ``size`` (default 17) with ``num_agents`` agents; see the module docstring."""
    n = check_int("num_agents", num_agents, minimum=1)
    seed = check_seed(seed)
    w = check_int("corridor_width", corridor_width, minimum=1)
    h_, w_ = check_size("size", DEFAULT_SIZE if size is None else size, minimum=2 * w + 1)
    p = check_float("wall_removal", wall_removal, 0.0, 1.0)
    rng = np.random.default_rng(seed)
    obstacles = maze_obstacles(h_, w_, w, p, rng)
    starts, goals = sample_starts_goals(obstacles, n, rng)
    name = f"mazes-{h_}x{w_}-w{w}-r{p:g}-n{n}-s{seed}"
    return MapInstance(obstacles=obstacles, starts=starts, goals=goals, name=name)
