"""Seeded MAPF map-instance generators for POGEMA.

``generate(family, num_agents, seed, size=None, **options) -> MapInstance``; the families
and their generators are listed in one place, :data:`MAP_FAMILIES`:

============  =====================================  ==============  =========================
family        generator                              default size    options (defaults)
============  =====================================  ==============  =========================
``random``    :func:`random_maps.generate_random`    16 x 16         ``density=0.2``,
                                                                     ``single_component=False``
``mazes``     :func:`mazes.generate_maze`            17 x 17         ``corridor_width=1``,
                                                                     ``wall_removal=0.2``
``warehouse`` :func:`warehouse.generate_warehouse`   derived: 33x46  ``preset="default"``,
                                                                     ``shelf_width`` ...
``file``      :func:`loader.generate_from_file`      the map's       ``path``, ``map_name``,
                                                                     ``map_str``
``benchmark_  :func:`benchmark_ranges.                drawn 17-21,    ``size_min=17``,
random``      generate_benchmark_random`             padded to 21    ``size_max=21``,
                                                                     ``density_min=0.1``,
                                                                     ``density_max=0.3``,
                                                                     ``pad=True``
``benchmark_  :func:`benchmark_ranges.                drawn 17-21,    ``size_min``, ``size_max``,
mazes``       generate_benchmark_mazes`              padded to 21    ``pad``
============  =====================================  ==============  =========================

Every generator takes ``(num_agents, seed, size=None, **options)``, draws all its
randomness from ``numpy.random.default_rng(seed)`` (same seed -> identical instance) and
returns a :class:`MapInstance` (unpadded ``(H, W)`` bool obstacles, ``(N, 2)`` int64
``(row, col)`` starts and goals, a name). Starts are distinct, goals are distinct, no
agent starts on its goal, and each start can reach its goal (4-connected). ``random`` and
the benchmark families place agents as ``pogema_v0`` does (each start in its goal's
component); the other families put all agents in one component.
Bad arguments raise ``ValueError`` naming the value and what is allowed.

Helpers: :func:`bfs_distances` (vectorised distance maps to all goals at once),
:func:`connected_components`, :func:`sample_starts_goals`, map strings and yaml files in
:mod:`ucmar.envs.maps.loader`. Rendering lives in :mod:`ucmar.envs.render`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from .benchmark_ranges import generate_benchmark_mazes, generate_benchmark_random
from .common import (
    UNREACHABLE,
    MapInstance,
    bfs_distances,
    connected_components,
    pad_like_pogema,
    sample_starts_goals,
)
from .loader import (
    EXAMPLE_MAPS_PATH,
    ParsedMap,
    generate_from_file,
    instance_from_map,
    load_maps,
    parse_map_string,
)
from .mazes import generate_maze
from .random_maps import generate_random
from .warehouse import WAREHOUSE_PRESETS, generate_warehouse

__all__ = [
    "EXAMPLE_MAPS_PATH",
    "MAP_FAMILIES",
    "UNREACHABLE",
    "WAREHOUSE_PRESETS",
    "MapInstance",
    "ParsedMap",
    "bfs_distances",
    "connected_components",
    "family_options",
    "generate",
    "generate_from_file",
    "generate_maze",
    "generate_random",
    "generate_warehouse",
    "instance_from_map",
    "load_maps",
    "pad_like_pogema",
    "parse_map_string",
    "sample_starts_goals",
]

MAP_FAMILIES: dict[str, Callable[..., MapInstance]] = {
    "random": generate_random,
    "mazes": generate_maze,
    "warehouse": generate_warehouse,
    "file": generate_from_file,
    "benchmark_random": generate_benchmark_random,
    "benchmark_mazes": generate_benchmark_mazes,
}
"""Family name -> generator ``fn(num_agents, seed, size=None, **options) -> MapInstance``;
the names are :data:`ucmar.config.MAP_FAMILY_NAMES`, in its order (what the config checks
``env.family`` against without importing the generators; a test holds the two equal)."""


def family_options(family: str) -> dict[str, object]:
    """The keyword options of ``family``'s generator and their defaults."""
    fn = _lookup(family)
    return {p.name: p.default for p in inspect.signature(fn).parameters.values()
            if p.kind is inspect.Parameter.KEYWORD_ONLY}


def _lookup(family: str) -> Callable[..., MapInstance]:
    if not isinstance(family, str) or family not in MAP_FAMILIES:
        raise ValueError(f"family={family!r} is not valid; expected one of {sorted(MAP_FAMILIES)}")
    return MAP_FAMILIES[family]


def generate(family: str, num_agents: int, seed: int, size=None, **options) -> MapInstance:
    """One instance of map ``family`` with ``num_agents`` agents, fully determined by ``seed``.

    Args:
        family: a key of :data:`MAP_FAMILIES`.
        num_agents: ``N >= 1``.
        seed: a non-negative integer.
        size: the map side or ``(height, width)``; ``None`` = the family's default.
        **options: the family's keyword options (see :func:`family_options`).

    Raises:
        ValueError: unknown family or option, bad value, or too many agents for the map.
    """
    fn = _lookup(family)
    allowed = family_options(family)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"option(s) {unknown} are not valid for family {family!r}; "
                         f"expected some of {sorted(allowed)}")
    return fn(num_agents, seed, size, **options)
