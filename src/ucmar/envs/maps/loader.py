"""Map strings and map files in the POGEMA benchmark's ``maps.yaml`` format.

A map file is a YAML mapping ``name -> map string``; a map string has one row per line
(blank lines and surrounding whitespace ignored, all rows the same length). Characters,
with POGEMA's meaning (``GridConfig.str_map_to_list``):

* ``.`` free, ``#`` obstacle;
* ``a``-``z``: the start of agent ``a``..``z``; ``A``-``Z``: the goal of the agent of the
  same letter (fixed tasks; agents ordered by letter);
* ``@`` a free cell in the start pool only, ``$`` in the goal pool only, ``!`` free but in
  neither pool. If any of ``@ $ !`` appears, the map uses pools: the start pool is ``@``
  plus ``.``, the goal pool ``$`` plus ``.``. Fixed letters and pools cannot be mixed.

:func:`instance_from_map` turns a map string into a :class:`MapInstance`:

* fixed letters: agents ``a, b, ...`` (the first ``num_agents`` of them; ``None`` = all) at
  their marked starts/goals; the seed is unused; each start must reach its goal;
* pools, or plain maps (pools = all free cells): starts/goals sampled by
  :func:`ucmar.envs.maps.common.sample_starts_goals` (all ``2N`` cells distinct, one
  connected component).

The ``file`` family (:func:`generate_from_file`) loads a yaml (default: the shipped
:data:`EXAMPLE_MAPS_PATH`) and builds an instance from map ``map_name``; with
``map_name=None`` the map is drawn by the seed among the file's maps (sorted by name),
which can mix map shapes (a batched env needs one shape: name the map then).
Loaded files are cached by path and modification time.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from .common import MapInstance, check_int, check_seed, connected_components, sample_starts_goals

__all__ = [
    "ALLOWED_CHARS",
    "EXAMPLE_MAPS_PATH",
    "ParsedMap",
    "generate_from_file",
    "instance_from_map",
    "load_maps",
    "parse_map_string",
]

EXAMPLE_MAPS_PATH = Path(__file__).resolve().parent / "data" / "example_maps.yaml"
ALLOWED_CHARS = ".#@$!a-zA-Z"
_POOL_CHARS = frozenset("@$!")


class ParsedMap(NamedTuple):
    """A parsed map string.

    ``obstacles`` ``(H, W)`` bool; ``starts`` / ``goals``: letter -> ``(row, col)`` of the fixed
    tasks (empty without letters); ``start_pool`` / ``goal_pool``: ``(K, 2)`` int64 cells, or
    ``None`` when the map has no pool characters (then every free cell is a candidate).
    """

    obstacles: np.ndarray
    starts: dict[str, tuple[int, int]]
    goals: dict[str, tuple[int, int]]
    start_pool: np.ndarray | None
    goal_pool: np.ndarray | None


def parse_map_string(map_str: str) -> ParsedMap:
    """Parse a POGEMA map string (see the module docstring); ValueError on bad input."""
    if not isinstance(map_str, str):
        raise ValueError(f"a map string must be a str, got {type(map_str).__name__}")
    rows = [line.strip() for line in map_str.splitlines()]
    rows = [r for r in rows if r]
    if not rows:
        raise ValueError("the map string is empty; expected rows of "
                         f"{ALLOWED_CHARS!r} characters")
    width = len(rows[0])
    for r, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"row {r} of the map has {len(row)} characters but row 0 has "
                             f"{width}; all rows must have the same length")
    h = len(rows)
    obstacles = np.zeros((h, width), dtype=bool)
    starts: dict[str, tuple[int, int]] = {}
    goals: dict[str, tuple[int, int]] = {}
    start_only = np.zeros((h, width), dtype=bool)
    goal_only = np.zeros((h, width), dtype=bool)
    neither = np.zeros((h, width), dtype=bool)
    uses_pools = False
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch == ".":
                continue
            if ch == "#":
                obstacles[r, c] = True
            elif ch == "@":
                start_only[r, c] = uses_pools = True
            elif ch == "$":
                goal_only[r, c] = uses_pools = True
            elif ch == "!":
                neither[r, c] = uses_pools = True
            elif "a" <= ch <= "z" or "A" <= ch <= "Z":
                table, kind = (starts, "start") if ch.islower() else (goals, "goal")
                key = ch.lower()
                if key in table:
                    raise ValueError(f"the {kind} of agent {key!r} appears twice: at "
                                     f"(row, col) {table[key]} and {(r, c)}")
                table[key] = (r, c)
            else:
                raise ValueError(f"unsupported character {ch!r} at (row {r}, col {c}) of the "
                                 f"map; allowed: '.' free, '#' obstacle, 'a'-'z' starts, "
                                 f"'A'-'Z' their goals, '@' start pool, '$' goal pool, "
                                 f"'!' free outside pools")
    if set(starts) != set(goals):
        lone = sorted(set(starts) ^ set(goals))
        raise ValueError(f"agents {lone} have a start without a goal or a goal without a start "
                         f"(lowercase = start, uppercase = goal)")
    if starts and uses_pools:
        raise ValueError("the map mixes fixed agents (letters) with pool characters "
                         "('@', '$', '!'); use one or the other")
    start_pool = goal_pool = None
    if uses_pools:
        plain = ~obstacles & ~start_only & ~goal_only & ~neither
        start_pool = np.argwhere(plain | start_only).astype(np.int64)
        goal_pool = np.argwhere(plain | goal_only).astype(np.int64)
    starts = dict(sorted(starts.items()))
    goals = dict(sorted(goals.items()))
    return ParsedMap(obstacles, starts, goals, start_pool, goal_pool)


def _instance_from_parsed(parsed: ParsedMap, num_agents, rng: np.random.Generator,
                          name: str) -> MapInstance:
    obstacles = parsed.obstacles
    if parsed.starts:
        letters = list(parsed.starts)
        if num_agents is None:
            n = len(letters)
        else:
            n = check_int("num_agents", num_agents, minimum=1)
            if n > len(letters):
                raise ValueError(f"num_agents={n} is too many: the map fixes {len(letters)} "
                                 f"agents ({''.join(letters)}); expected num_agents <= "
                                 f"{len(letters)}")
        letters = letters[:n]
        starts = np.array([parsed.starts[k] for k in letters], dtype=np.int64)
        goals = np.array([parsed.goals[k] for k in letters], dtype=np.int64)
        labels, _ = connected_components(obstacles)
        for k, s, g in zip(letters, starts, goals):
            if labels[s[0], s[1]] != labels[g[0], g[1]]:
                raise ValueError(f"agent {k!r} cannot reach its goal: start {tuple(s.tolist())} "
                                 f"and goal {tuple(g.tolist())} are in different components")
    else:
        if num_agents is None:
            raise ValueError("num_agents=None is only valid for maps with fixed agents "
                             "(letters); expected an integer >= 1")
        n = check_int("num_agents", num_agents, minimum=1)
        starts, goals = sample_starts_goals(obstacles, n, rng, start_pool=parsed.start_pool,
                                            goal_pool=parsed.goal_pool)
    return MapInstance(obstacles=obstacles, starts=starts, goals=goals, name=name)


def instance_from_map(map_str: str, num_agents: int | None, seed: int = 0,
                      name: str = "map") -> MapInstance:
    """A :class:`MapInstance` from a map string (see the module docstring for the rules).

    The instance is named ``f"{name}-n{N}-s{seed}"``.
    """
    seed = check_seed(seed)
    parsed = parse_map_string(map_str)
    inst = _instance_from_parsed(parsed, num_agents, np.random.default_rng(seed), "")
    return MapInstance(inst.obstacles, inst.starts, inst.goals,
                       name=f"{name}-n{inst.num_agents}-s{seed}")


@functools.lru_cache(maxsize=32)
def _load_cached(path: str, mtime_ns: int, size: int) -> tuple[tuple[str, str], ...]:
    with open(path, encoding="utf-8") as fh:
        try:
            data = yaml.safe_load(fh)
        except yaml.YAMLError as exc:
            raise ValueError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict) or not data:
        raise ValueError(f"{path} must hold a non-empty YAML mapping of map name -> map "
                         f"string, got {type(data).__name__}")
    out = []
    for key, value in data.items():
        if not isinstance(value, str):
            raise ValueError(f"map {key!r} in {path} is a {type(value).__name__}, expected a "
                             f"map string")
        try:
            parse_map_string(value)
        except ValueError as exc:
            raise ValueError(f"map {key!r} in {path}: {exc}") from exc
        out.append((str(key), value))
    return tuple(out)


def load_maps(path: str | os.PathLike | None = None) -> dict[str, str]:
    """Load a ``maps.yaml`` file (default :data:`EXAMPLE_MAPS_PATH`) as ``{name: map string}``.

    Every map string is checked by :func:`parse_map_string`; a ValueError names the map.
    """
    path = EXAMPLE_MAPS_PATH if path is None else Path(path)
    path = Path(path).resolve()
    if not path.is_file():
        raise ValueError(f"map file {str(path)!r} does not exist")
    st = path.stat()
    return dict(_load_cached(str(path), st.st_mtime_ns, st.st_size))


def generate_from_file(num_agents: int, seed: int, size=None, *,
                       path: str | os.PathLike | None = None, map_name: str | None = None,
                       map_str: str | None = None) -> MapInstance:
    """The ``file`` family: an instance of a map from a yaml file or a given map string.

    Args:
        num_agents: agents (for maps with letters: at most the number of letters).
        seed: draws the map (when ``map_name`` is ``None``) and the starts/goals.
        size: must be ``None`` or the map's ``(height, width)`` (an int for square maps).
        path: the yaml file (default: the shipped example maps).
        map_name: which map of the file; ``None`` = drawn by the seed.
        map_str: a map string to use instead of a file (``path``/``map_name`` ignored).
    """
    seed = check_seed(seed)
    rng = np.random.default_rng(seed)
    if map_str is not None:
        name, text = "map", map_str
    else:
        maps = load_maps(path)
        names = sorted(maps)
        if map_name is None:
            name = names[int(rng.integers(len(names)))]
        elif map_name not in maps:
            raise ValueError(f"map_name={map_name!r} is not in {str(path or EXAMPLE_MAPS_PATH)!r};"
                             f" expected one of {names}")
        else:
            name = map_name
        text = maps[name]
    parsed = parse_map_string(text)
    h, w = parsed.obstacles.shape
    if size is not None:
        wanted = tuple(size) if isinstance(size, tuple | list) else (size, size)
        if wanted != (h, w):
            raise ValueError(f"size={size!r} does not match map {name!r}, which is {h}x{w}; "
                             f"expected size=None or {(h, w)}")
    inst = _instance_from_parsed(parsed, num_agents, rng, "")
    return MapInstance(inst.obstacles, inst.starts, inst.goals,
                       name=f"file-{name}-n{inst.num_agents}-s{seed}")
