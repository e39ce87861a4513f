"""The POGEMA benchmark's map distributions: ``benchmark_random`` and ``benchmark_mazes``.

The POGEMA benchmark draws each map's parameters per seed, and these generators reproduce
that draw:

* ``benchmark_random``: the shape and obstacle density the way pogema-toolbox's
  ``MapRangeSettings.sample(seed)`` draws them (with ``rng = numpy.random.default_rng(seed)``,
  ``width = rng.integers(size_min, size_max + 1)``, then ``height`` the same way, then
  ``density = rng.uniform(density_min, density_max)``; defaults: 17-21 cells, density
  0.1-0.3), then :func:`~ucmar.envs.maps.random_maps.generate_random` (POGEMA's own
  obstacle and start/goal code) at ``(height, width)`` and ``density``, with the same seed.
* ``benchmark_mazes``: the benchmark's own maze generator
  (:mod:`~ucmar.envs.maps.wall_growth`: pogema-toolbox's ``MazeRangeSettings`` draw and
  ``MazeGenerator``, a wall-growing generator from PRIMAL2; the same seed gives the same
  map, which reproduces the benchmark's 128 published Mazes at seeds 0-127), with
  POGEMA's own start and goal placement for the same seed. Its sides are odd (17, 19 or
  21). Before 2026-12-22 this family drew ucmar's ``mazes`` generator (a recursive
  backtracker, corridors one cell wide everywhere) at the drawn shape instead.

A batched env needs one map shape, so the map is padded at the bottom and the right to
``size_max x size_max`` (``pad=True``, the default) the way POGEMA draws the world around a
map: a one-cell obstacle ring just outside it (row ``height`` and column ``width``), and free
cells beyond the ring, which no agent can reach. Starts and goals keep their ``(row, col)``
and nothing an agent can do changes; what it sees differs from ``pogema_v0`` on the
unpadded map only where its view reaches POGEMA's own ring around the padded grid beyond
the map's ring (row and column ``size_max``, and the top and left rows of that ring past the
map's corner): a second wall line in the unreachable outside. ``pad=False`` gives
the map at its drawn shape (for writing benchmark files). ``size`` must be ``None`` or the
padded side, since the shape is drawn per seed.
"""

from __future__ import annotations

import numpy as np

from .common import MapInstance, check_float, check_int, check_seed, pad_like_pogema
from .random_maps import generate_random, pogema_starts_goals
from .wall_growth import sample_maze_settings, wall_growth_obstacles

__all__ = ["generate_benchmark_mazes", "generate_benchmark_random", "sample_shape"]

SIZE_MIN, SIZE_MAX = 17, 21
DENSITY_MIN, DENSITY_MAX = 0.1, 0.3


def sample_shape(seed: int, size_min: int = SIZE_MIN, size_max: int = SIZE_MAX,
                 density_min: float = DENSITY_MIN,
                 density_max: float = DENSITY_MAX) -> tuple[int, int, float]:
    """``(height, width, density)`` drawn for ``seed`` as the benchmark's generator draws them."""
    seed = check_seed(seed)
    lo = check_int("size_min", size_min, minimum=3)
    hi = check_int("size_max", size_max, minimum=lo)
    d_lo = check_float("density_min", density_min, 0.0, 1.0)
    d_hi = check_float("density_max", density_max, d_lo, 1.0)
    rng = np.random.default_rng(seed)
    width = int(rng.integers(lo, hi + 1))
    height = int(rng.integers(lo, hi + 1))
    density = float(rng.uniform(d_lo, d_hi))
    return height, width, density


def _check_padded_size(size, size_max: int, pad: bool) -> None:
    if size is None or (pad and size in (size_max, (size_max, size_max), [size_max, size_max])):
        return
    raise ValueError(f"size={size!r} is not valid for a benchmark family: the map shape is "
                     f"drawn per seed in [size_min, size_max]; expected size=None (null)"
                     + (f" or {size_max}" if pad else ""))


def _finish(inst: MapInstance, name: str, size_max: int, pad: bool) -> MapInstance:
    return pad_like_pogema(inst, (size_max, size_max), name) if pad else MapInstance(
        obstacles=inst.obstacles, starts=inst.starts, goals=inst.goals, name=name)


def _check_pad(pad) -> None:
    if not isinstance(pad, bool | np.bool_):
        raise ValueError(f"pad={pad!r} is not valid; expected True or False")


def generate_benchmark_random(num_agents: int, seed: int, size=None, *, size_min: int = SIZE_MIN,
                              size_max: int = SIZE_MAX, density_min: float = DENSITY_MIN,
                              density_max: float = DENSITY_MAX, pad: bool = True) -> MapInstance:
    """A POGEMA random map of the benchmark's drawn shape and density (module docstring)."""
    _check_pad(pad)
    height, width, density = sample_shape(seed, size_min, size_max, density_min, density_max)
    _check_padded_size(size, size_max, pad)
    inst = generate_random(num_agents, seed, (height, width), density=density)
    name = f"benchmark-random-{height}x{width}-d{density:.3f}-n{num_agents}-s{seed}"
    return _finish(inst, name, size_max, pad)


def generate_benchmark_mazes(num_agents: int, seed: int, size=None, *, size_min: int = SIZE_MIN,
                             size_max: int = SIZE_MAX, pad: bool = True) -> MapInstance:
    """A maze of the benchmark's own generator for ``seed``, POGEMA's placement (module
    docstring)."""
    _check_pad(pad)
    n = check_int("num_agents", num_agents, minimum=1)
    settings = sample_maze_settings(seed, size_min, size_max)
    _check_padded_size(size, size_max, pad)
    obstacles = wall_growth_obstacles(settings, seed)
    height, width = obstacles.shape
    starts, goals = pogema_starts_goals(obstacles, n, seed, f"maze ({height}x{width}, "
                                        f"seed={seed})")
    name = f"benchmark-mazes-{height}x{width}-n{n}-s{seed}"
    return _finish(MapInstance(obstacles=obstacles, starts=starts, goals=goals, name=name),
                   name, size_max, pad)
