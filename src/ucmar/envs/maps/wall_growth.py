"""Wall-growing mazes: the POGEMA benchmark's Mazes generator (PRIMAL2's, as pogema-toolbox
draws it).

The POGEMA benchmark's 128 Mazes maps (``validation-mazes-seed-000`` .. ``-127``) are
pogema-toolbox's ``MazeGenerator.generate_maze`` of ``MazeRangeSettings(width_min=17,
width_max=21, height_min=17, height_max=21).sample(seed)`` for seeds 0-127, a generator
that pogema-toolbox adapts from PRIMAL2's map generator. This module reproduces that
procedure so that a seed gives the same map (checked against pogema-toolbox 0.1.1 on the
benchmark's 128 maps and on 600 other seeds); ``ucmar.envs.maps.benchmark_ranges`` builds
the ``benchmark_mazes`` family on it.

:func:`sample_maze_settings` draws, from ``numpy.random.default_rng(seed)``, in this order:
``width`` and ``height`` (integers in ``[size_min, size_max]``), ``density`` (uniform in
``[0, 1]``), ``components`` (integer in ``[1, 8]``) and ``go_straight`` (uniform in
``[0.75, 0.85]``).

:func:`wall_growth_obstacles` then builds, from a fresh ``default_rng(seed)``:

1. A grid of ``H x W = (2 (height // 2) + 3) x (2 (width // 2) + 3)`` cells with a wall ring.
   Walls grow on the lattice of even ``(row, col)``: "posts" two cells apart, joined by
   the cell between them.
2. ``int(H * W * density // components)`` walls, each a random walk from a post drawn
   uniformly (``row = 2 * integers(0, H // 2)``, then ``col`` likewise; set to wall) of
   ``components`` steps. A step picks one of the posts two cells left, right, up or down
   that lie on the grid, ring included (in that order), the one straight ahead with weight
   ``go_straight`` and the others ``1 - go_straight`` (uniform at the first step, where
   there is no direction yet); if the chosen post is free, it and the cell between become
   walls and the walk moves there, else the walk stays (but its direction turns).
3. The ring is cut away: the map is ``(H - 2) x (W - 2)``, odd on both sides (17, 19 or
   21 for the benchmark's range). Cells at even ``(row, col)`` of the map are never walls.

Walls may enclose free cells; POGEMA's placement (:mod:`ucmar.envs.maps.benchmark_ranges`)
keeps each agent's start and goal in one component.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import check_int, check_seed

__all__ = ["MazeSettings", "sample_maze_settings", "wall_growth_obstacles"]

DENSITY_RANGE = (0.0, 1.0)
COMPONENTS_RANGE = (1, 8)
GO_STRAIGHT_RANGE = (0.75, 0.85)
_STEPS = ((0, -2), (0, 2), (-2, 0), (2, 0))  # (d_row, d_col): left, right, up, down


@dataclass(frozen=True)
class MazeSettings:
    """One maze's drawn parameters (:func:`sample_maze_settings`).

    Attributes:
        height, width: the drawn sides; the map is ``2 * (side // 2) + 1`` cells.
        density: walls grown per cell of the ringed grid, times ``components``.
        components: steps of each wall's random walk.
        go_straight: the weight of carrying on in the walk's direction.
    """

    height: int
    width: int
    density: float
    components: int
    go_straight: float


def sample_maze_settings(seed: int, size_min: int, size_max: int) -> MazeSettings:
    """The benchmark's draw of a maze's parameters for ``seed`` (module docstring)."""
    seed = check_seed(seed)
    lo = check_int("size_min", size_min, minimum=3)
    hi = check_int("size_max", size_max, minimum=lo)
    rng = np.random.default_rng(seed)
    width = int(rng.integers(lo, hi + 1))
    height = int(rng.integers(lo, hi + 1))
    density = float(rng.uniform(*DENSITY_RANGE))
    components = int(rng.integers(COMPONENTS_RANGE[0], COMPONENTS_RANGE[1] + 1))
    go_straight = float(rng.uniform(*GO_STRAIGHT_RANGE))
    return MazeSettings(height, width, density, components, go_straight)


def _next_post(row: int, col: int, shape: tuple[int, int], heading: tuple[int, int],
               go_straight: float, rng: np.random.Generator) -> tuple[int, int]:
    """The post one step of a wall's walk from ``(row, col)`` aims at (step 2)."""
    h, w = shape
    ahead = (row + heading[0], col + heading[1])
    inside = (col > 1, col < w - 2, row > 1, row < h - 2)  # on the grid (ring included)
    posts = [(row + dr, col + dc) for (dr, dc), ok in zip(_STEPS, inside) if ok]
    weights = [go_straight if post == ahead else 1.0 - go_straight for post in posts]
    if all(p == go_straight for p in weights):
        weights = [1.0 / len(weights)] * len(weights)
    else:
        total = sum(weights)
        weights = [p / total for p in weights]
    return posts[int(rng.choice(len(posts), p=weights))]


def wall_growth_obstacles(settings: MazeSettings, seed: int) -> np.ndarray:
    """``(2 (height // 2) + 1, 2 (width // 2) + 1)`` bool obstacles of the maze of
    ``settings`` and ``seed`` (module docstring)."""
    seed = check_seed(seed)
    rng = np.random.default_rng(seed)
    h, w = 2 * (settings.height // 2) + 3, 2 * (settings.width // 2) + 3
    grid = np.zeros((h, w), dtype=bool)
    grid[[0, -1], :] = True
    grid[:, [0, -1]] = True
    walls = int(h * w * settings.density // settings.components)
    for _ in range(walls):
        col = int(rng.integers(0, w // 2)) * 2
        row = int(rng.integers(0, h // 2)) * 2
        grid[row, col] = True
        heading = (0, 0)
        for _ in range(settings.components):
            r, c = _next_post(row, col, (h, w), heading, settings.go_straight, rng)
            heading = (r - row, c - col)
            if not grid[r, c]:
                grid[r, c] = grid[(r + row) // 2, (c + col) // 2] = True
                row, col = r, c
    return grid[1:-1, 1:-1].copy()
