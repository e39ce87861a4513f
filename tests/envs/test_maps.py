"""Tests of ucmar.envs.maps: generators, loader, sampling and vectorised BFS distances.

Reference values are worked out by hand or checked with the plain-Python BFS below,
independent of the package's own component and distance code.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from ucmar.config import MAP_FAMILY_NAMES
from ucmar.envs.maps import (
    EXAMPLE_MAPS_PATH,
    MAP_FAMILIES,
    MapInstance,
    bfs_distances,
    family_options,
    generate,
    instance_from_map,
    load_maps,
    parse_map_string,
    sample_starts_goals,
)

# --------------------------------------------------------------------------- helpers


def plain_bfs(obstacles, src):
    """Distances from src over free 4-neighbours, as a dict cell -> distance."""
    obs = np.asarray(obstacles, dtype=bool)
    h, w = obs.shape
    src = (int(src[0]), int(src[1]))
    dist = {src: 0}
    queue = deque([src])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= nr < h and 0 <= nc < w and not obs[nr, nc] and (nr, nc) not in dist:
                dist[(nr, nc)] = dist[(r, c)] + 1
                queue.append((nr, nc))
    return dist


def grid_from(rows):
    return np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)


def check_valid(inst: MapInstance, one_component: bool):
    n = inst.num_agents
    assert inst.obstacles.dtype == bool and inst.obstacles.ndim == 2
    assert inst.starts.shape == (n, 2) and inst.goals.shape == (n, 2)
    assert inst.starts.dtype == np.int64 and inst.goals.dtype == np.int64
    starts = [tuple(p) for p in inst.starts.tolist()]
    goals = [tuple(p) for p in inst.goals.tolist()]
    assert len(set(starts)) == n and len(set(goals)) == n
    assert len(set(starts) | set(goals)) == 2 * n  # no goal on any start
    for s, g in zip(starts, goals):
        assert not inst.obstacles[s] and not inst.obstacles[g]
        assert g in plain_bfs(inst.obstacles, s)
    if one_component:
        reach = plain_bfs(inst.obstacles, starts[0])
        assert all(p in reach for p in starts + goals)


CASES = [
    ("random", 8, {}),
    ("random", 16, {"single_component": True}),
    ("mazes", 8, {}),
    ("mazes", 6, {"corridor_width": 2, "wall_removal": 0.0}),
    ("warehouse", 6, {"preset": "small"}),
    ("warehouse", 32, {}),
    ("file", 4, {"map_name": "room-8x8"}),
    ("file", 5, {"map_name": "pools-5x9"}),
    ("benchmark_random", 32, {}),
    ("benchmark_mazes", 32, {}),
]


# --------------------------------------------------------------------------- all families
def test_registry_lists_the_families():
    assert {"random", "mazes", "warehouse", "file", "benchmark_random",
            "benchmark_mazes"} == set(MAP_FAMILIES)
    # the config's list of names (what validate checks env.family against) is the registry's
    assert tuple(MAP_FAMILIES) == MAP_FAMILY_NAMES
    assert family_options("mazes") == {"corridor_width": 1, "wall_removal": 0.2}
    assert family_options("random") == {"density": 0.2, "single_component": False}


@pytest.mark.parametrize("family,n,opts", CASES)
def test_deterministic_valid_and_varied(family, n, opts):
    insts = [generate(family, n, seed, **opts) for seed in range(6)]
    again = generate(family, n, 3, **opts)
    assert again == insts[3]
    assert np.array_equal(again.starts, insts[3].starts)
    one_component = not (family in ("random", "benchmark_random")
                         and not opts.get("single_component"))
    for inst in insts:
        check_valid(inst, one_component)
        assert inst.num_agents == n
    keys = {(inst.obstacles.tobytes(), inst.starts.tobytes(), inst.goals.tobytes())
            for inst in insts}
    assert len(keys) == 6


def test_default_sizes():
    assert generate("random", 4, 0).shape == (16, 16)
    assert generate("mazes", 4, 0).shape == (17, 17)
    assert generate("warehouse", 4, 0).shape == (33, 46)
    assert generate("random", 4, 0, size=(10, 12)).shape == (10, 12)
    assert generate("mazes", 4, 0, size=21).shape == (21, 21)


def test_instance_arrays_are_read_only():
    inst = generate("mazes", 4, 0)
    with pytest.raises(ValueError):
        inst.starts[0, 0] = 5
    with pytest.raises(ValueError):
        inst.obstacles[0, 0] = True


# --------------------------------------------------------------------------- random
@pytest.mark.parametrize("seed", [0, 1, 7, 123])
def test_random_is_pogemas_own_instance(seed):
    from pogema import GridConfig, pogema_v0

    env = pogema_v0(GridConfig(num_agents=8, size=16, density=0.3, seed=seed, obs_radius=3))
    env.reset()
    grid = env.unwrapped.grid
    inst = generate("random", 8, seed, density=0.3)  # POGEMA's default density
    assert np.array_equal(inst.obstacles, grid.get_obstacles(ignore_borders=True).astype(bool))
    assert inst.starts.tolist() == [list(p) for p in grid.get_agents_xy(ignore_borders=True)]
    assert inst.goals.tolist() == [list(p) for p in grid.get_targets_xy(ignore_borders=True)]


def test_random_density():
    fractions = [generate("random", 2, s, density=0.3).obstacles.mean() for s in range(20)]
    assert abs(np.mean(fractions) - 0.3) < 0.03  # 5120 Bernoulli(0.3) cells: sd 0.0064
    assert generate("random", 2, 0, density=0.0).obstacles.sum() == 0


def test_random_pogema_kwargs_round_trip():
    from pogema import GridConfig
    from pogema.grid import Grid

    inst = generate("random", 6, 5)
    grid = Grid(GridConfig(**inst.to_pogema_kwargs(), obs_radius=2))
    assert np.array_equal(grid.get_obstacles(ignore_borders=True).astype(bool), inst.obstacles)
    assert [list(p) for p in grid.get_agents_xy(ignore_borders=True)] == inst.starts.tolist()


# --------------------------------------------------------------------------- mazes
def free_graph(obs):
    free = ~obs
    vertices = int(free.sum())
    edges = int((free[1:, :] & free[:-1, :]).sum() + (free[:, 1:] & free[:, :-1]).sum())
    return vertices, edges


def has_free_2x2(obs):
    free = ~obs
    return bool((free[1:, 1:] & free[:-1, 1:] & free[1:, :-1] & free[:-1, :-1]).any())


@pytest.mark.parametrize("seed", range(5))
def test_perfect_maze_is_a_one_wide_spanning_tree(seed):
    obs = generate("mazes", 4, seed, size=17, wall_removal=0.0).obstacles
    assert not has_free_2x2(obs)
    # 9x9 rooms + 80 tree passages (each a free cell) = 161 free cells, connected, a tree
    v, e = free_graph(obs)
    assert v == 81 + 80
    assert e == v - 1
    start = tuple(np.argwhere(~obs)[0])
    assert len(plain_bfs(obs, start)) == v
    # dead ends exist: free cells with exactly one free neighbour
    free = ~obs
    p = np.pad(free, 1)
    deg = p[:-2, 1:-1].astype(int) + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:]
    assert ((deg == 1) & free).sum() >= 2


def test_maze_wall_removal_makes_loops_but_corridors_stay_one_wide():
    obs = generate("mazes", 4, 0, size=17, wall_removal=0.2).obstacles
    v, e = free_graph(obs)
    # 64 closed walls after the tree; round(0.2 * 64) = 13 opened -> 13 independent cycles
    assert v == 161 + 13 and e == v - 1 + 13
    assert not has_free_2x2(obs)
    full = generate("mazes", 4, 0, size=17, wall_removal=1.0).obstacles
    assert full.sum() == 64  # only the 8x8 lattice pillars remain
    assert not has_free_2x2(full)


def test_maze_corridor_width_two_and_even_size():
    obs = generate("mazes", 4, 1, size=17, corridor_width=2, wall_removal=0.0).obstacles
    # 6x6 rooms of 2x2 cells + 35 passages of 2 cells
    assert (~obs).sum() == 36 * 4 + 35 * 2
    assert has_free_2x2(obs)
    start = tuple(np.argwhere(~obs)[0])
    assert len(plain_bfs(obs, start)) == (~obs).sum()
    even = generate("mazes", 4, 1, size=16, wall_removal=0.0).obstacles
    assert even.shape == (16, 16) and even[15].all() and even[:, 15].all()
    assert not has_free_2x2(even)


# --------------------------------------------------------------------------- warehouse
SMALL_WAREHOUSE = [
    ".............",
    "...###.###...",
    ".............",
    "...###.###...",
    ".............",
    "...###.###...",
    ".............",
]


def test_small_warehouse_layout_by_hand():
    inst = generate("warehouse", 3, 0, preset="small")
    assert inst.to_map_string() == "\n".join(SMALL_WAREHOUSE)
    custom = generate("warehouse", 2, 0, shelf_width=2, shelf_height=2, num_shelf_rows=1,
                      num_shelf_cols=3, corridor_width=2, side_margin=1)
    # H = 1*2 + 2*2 = 6, W = 2*1 + 3*2 + 4*2 = 16
    assert custom.shape == (6, 16) and custom.obstacles.sum() == 12


@pytest.mark.parametrize("preset,n", [("small", 28), ("default", 192)])
def test_warehouse_starts_in_margins_goals_next_to_shelves(preset, n):
    margin = {"small": 2, "default": 5}[preset]
    for seed in range(3):
        inst = generate("warehouse", n, seed, preset=preset)
        h, w = inst.shape
        obs = inst.obstacles
        cols = inst.starts[:, 1]
        assert np.all((cols < margin) | (cols >= w - margin))
        for r, c in inst.goals.tolist():
            assert margin <= c < w - margin
            nbrs = [(r + dr, c + dc) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]
            assert any(0 <= a < h and 0 <= b < w and obs[a, b] for a, b in nbrs)
        check_valid(inst, one_component=True)


def test_warehouse_default_is_33x46_with_720_shelf_cells():
    inst = generate("warehouse", 1, 0)
    assert inst.shape == (33, 46) and inst.obstacles.sum() == 8 * 5 * 3 * 6


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("call,needle", [
    (lambda: generate("nope", 4, 0), "'nope'"),
    (lambda: generate("random", 4, 0, density=1.5), "density=1.5"),
    (lambda: generate("random", 4, 0, density=-0.1), "density=-0.1"),
    (lambda: generate("random", 4, 0, size=1), "size=1"),
    (lambda: generate("random", 0, 0), "num_agents=0"),
    (lambda: generate("random", 4, -3), "seed=-3"),
    (lambda: generate("random", 40, 0, size=4), "num_agents=40"),
    (lambda: generate("random", 4, 0, colour="red"), "colour"),
    (lambda: generate("mazes", 4, 0, wall_removal=2), "wall_removal=2"),
    (lambda: generate("mazes", 4, 0, corridor_width=0), "corridor_width=0"),
    (lambda: generate("mazes", 4, 0, size=4, corridor_width=2), "size=4"),
    (lambda: generate("mazes", 200, 0, size=9), "num_agents=200"),
    (lambda: generate("warehouse", 29, 0, preset="small"), "num_agents=29"),
    (lambda: generate("warehouse", 4, 0, preset="huge"), "preset='huge'"),
    (lambda: generate("warehouse", 4, 0, shelf_width=0), "shelf_width=0"),
    (lambda: generate("warehouse", 4, 0, size=32), "size=32"),
    (lambda: generate("file", 4, 0, map_name="missing"), "map_name='missing'"),
    (lambda: generate("file", 3, 0, map_name="swap-5x7"), "num_agents=3"),
])
def test_bad_inputs_name_the_value(call, needle):
    with pytest.raises(ValueError) as err:
        call()
    assert needle in str(err.value)


def test_unknown_family_lists_valid_ones():
    with pytest.raises(ValueError, match="mazes") as err:
        generate("maze", 4, 0)
    assert "random" in str(err.value) and "warehouse" in str(err.value)


@pytest.mark.parametrize("text,needles", [
    ("...\n.?.\n...", ["'?'", "row 1, col 1", "'#'"]),
    ("...\n..\n...", ["row 1", "2"]),
    ("a..\n...\n..B", ["'a'", "'b'"]),
    ("a.A\n@..", ["pool"]),
    ("", ["empty"]),
])
def test_bad_map_strings(text, needles):
    with pytest.raises(ValueError) as err:
        parse_map_string(text)
    for needle in needles:
        assert needle in str(err.value)


def test_map_instance_rejects_bad_tasks():
    obs = grid_from(["..#", "...", "..."])
    with pytest.raises(ValueError, match="obstacle"):
        MapInstance(obs, [[0, 2]], [[1, 1]])
    with pytest.raises(ValueError, match="share"):
        MapInstance(obs, [[0, 0], [0, 0]], [[1, 1], [2, 2]])
    with pytest.raises(ValueError, match="goal on its start"):
        MapInstance(obs, [[1, 1]], [[1, 1]])
    with pytest.raises(ValueError, match="outside"):
        MapInstance(obs, [[3, 0]], [[1, 1]])


def test_unreachable_fixed_goal_raises():
    with pytest.raises(ValueError, match="cannot reach"):
        instance_from_map("a#A\n.#.", None)


# --------------------------------------------------------------------------- map strings
@pytest.mark.parametrize("family,n,opts", CASES[:6])
def test_map_string_round_trip(family, n, opts):
    inst = generate(family, n, 11, **opts)
    parsed = parse_map_string(inst.to_map_string())
    assert np.array_equal(parsed.obstacles, inst.obstacles)
    assert parsed.starts == {} and parsed.start_pool is None
    if n > 26:
        with pytest.raises(ValueError, match="26"):
            inst.to_map_string(with_agents=True)
        return
    back = instance_from_map(inst.to_map_string(with_agents=True), n, seed=999)
    assert np.array_equal(back.obstacles, inst.obstacles)
    assert np.array_equal(back.starts, inst.starts) and np.array_equal(back.goals, inst.goals)


def test_to_map_string_by_hand():
    inst = MapInstance(grid_from(["..#", "#..", "..."]), [[0, 0], [2, 2]], [[1, 1], [0, 1]])
    assert inst.to_map_string() == "..#\n#..\n..."
    assert inst.to_map_string(with_agents=True) == "aB#\n#A.\n..b"


def test_parse_pools_follow_pogema():
    parsed = parse_map_string("@.$\n!#.")
    assert parsed.obstacles.tolist() == [[False, False, False], [False, True, False]]
    assert sorted(map(tuple, parsed.start_pool.tolist())) == [(0, 0), (0, 1), (1, 2)]
    assert sorted(map(tuple, parsed.goal_pool.tolist())) == [(0, 1), (0, 2), (1, 2)]


# --------------------------------------------------------------------------- loader
def test_shipped_example_maps():
    maps = load_maps()
    assert set(maps) == {"room-8x8", "swap-5x7", "pools-5x9"}
    assert EXAMPLE_MAPS_PATH.is_file()
    swap = instance_from_map(maps["swap-5x7"], None, name="swap")
    assert swap.starts.tolist() == [[1, 1], [3, 1]]
    assert swap.goals.tolist() == [[3, 5], [1, 5]]
    assert swap.name == "swap-n2-s0"
    one = generate("file", 1, 0, map_name="swap-5x7")
    assert one.starts.tolist() == [[1, 1]] and one.goals.tolist() == [[3, 5]]
    for seed in range(5):
        pools = generate("file", 10, seed, map_name="pools-5x9")
        assert np.all(pools.starts[:, 1] <= 6)  # '@' (cols 0-1) or '.' (cols 2-6)
        assert np.all(pools.goals[:, 1] >= 2)  # '$' (cols 7-8) or '.'
    # map_name=None draws a map by the seed, deterministically
    assert generate("file", 2, 4) == generate("file", 2, 4)
    assert len({generate("file", 2, s).shape for s in range(12)}) >= 2


def test_load_tmp_yaml(tmp_path):
    path = tmp_path / "maps.yaml"
    path.write_text("tiny: |-\n  ....\n  .##.\n  ....\nline: |-\n  ab..BA\n")
    maps = load_maps(path)
    assert maps == {"tiny": "....\n.##.\n....", "line": "ab..BA"}
    inst = generate("file", 3, 2, path=path, map_name="tiny")
    check_valid(inst, one_component=True)
    assert inst.shape == (3, 4) and inst.name == "file-tiny-n3-s2"
    line = generate("file", 2, 0, path=path, map_name="line")
    assert line.starts.tolist() == [[0, 0], [0, 1]] and line.goals.tolist() == [[0, 5], [0, 4]]
    bad = tmp_path / "bad.yaml"
    bad.write_text("- just\n- a list\n")
    with pytest.raises(ValueError, match="mapping"):
        load_maps(bad)
    bad.write_text("m1: |-\n  ..\n  .x\n")
    with pytest.raises(ValueError, match="'m1'"):
        load_maps(bad)
    with pytest.raises(ValueError, match="does not exist"):
        load_maps(tmp_path / "none.yaml")


# --------------------------------------------------------------------------- sampling
def test_sampling_fills_tight_pools():
    # start pool: the whole 1x4 corridor; goal pool: its left half -> starts must be the right
    obs = np.zeros((1, 4), dtype=bool)
    for seed in range(20):
        s, g = sample_starts_goals(obs, 2, np.random.default_rng(seed),
                                   start_pool=[[0, 0], [0, 1], [0, 2], [0, 3]],
                                   goal_pool=[[0, 0], [0, 1]])
        assert sorted(map(tuple, s.tolist())) == [(0, 2), (0, 3)]
        assert sorted(map(tuple, g.tolist())) == [(0, 0), (0, 1)]


def test_sampling_uses_the_largest_component():
    obs = grid_from(["....#..", "....#..", "....#.."])  # 12 cells left, 6 cells right
    for seed in range(10):
        s, g = sample_starts_goals(obs, 3, np.random.default_rng(seed))
        assert np.all(np.concatenate([s, g])[:, 1] < 4)
    with pytest.raises(ValueError, match="num_agents=7"):
        sample_starts_goals(obs, 7, np.random.default_rng(0))


# --------------------------------------------------------------------------- distances
HAND_MAP = [
    ".....",
    ".###.",
    "...#.",
    "##.##",
    ".#..#",
]
X = -1
HAND_D00 = [
    [0, 1, 2, 3, 4],
    [1, X, X, X, 5],
    [2, 3, 4, X, 6],
    [X, X, 5, X, X],
    [X, X, 6, 7, X],
]
HAND_D43 = [
    [7, 8, 9, 10, 11],
    [6, X, X, X, 12],
    [5, 4, 3, X, 13],
    [X, X, 2, X, X],
    [X, X, 1, 0, X],
]


def test_bfs_distances_hand_map():
    obs = grid_from(HAND_MAP)
    d = bfs_distances(obs, [[0, 0], [4, 3], [4, 0]])
    assert d.shape == (3, 5, 5) and np.issubdtype(d.dtype, np.integer)
    assert d[0].tolist() == HAND_D00
    assert d[1].tolist() == HAND_D43
    isolated = np.full((5, 5), X)
    isolated[4, 0] = 0
    assert d[2].tolist() == isolated.tolist()
    big = bfs_distances(obs, [[0, 0]], unreachable=10_000)
    assert big[0, 4, 0] == 10_000 and big[0, 1, 1] == 10_000 and big[0, 4, 3] == 7


def test_bfs_distances_one_row_and_one_column():
    row = grid_from(["...#.."])
    d = bfs_distances(row, [[0, 0], [0, 5]])
    assert d.tolist() == [[[0, 1, 2, X, X, X]], [[X, X, X, X, 1, 0]]]
    col = bfs_distances(row.T, [[2, 0]])
    assert col[0, :, 0].tolist() == [2, 1, 0, X, X, X]


@pytest.mark.parametrize("family,seed", [("random", 0), ("mazes", 1), ("random", 2)])
def test_bfs_distances_match_plain_bfs(family, seed):
    inst = generate(family, 6, seed)
    d = bfs_distances(inst.obstacles, inst.goals)
    for i, goal in enumerate(inst.goals):
        ref = np.full(inst.shape, -1)
        for (r, c), v in plain_bfs(inst.obstacles, goal).items():
            ref[r, c] = v
        assert np.array_equal(d[i], ref)


def test_bfs_distances_rejects_goal_on_obstacle():
    with pytest.raises(ValueError, match="obstacle"):
        bfs_distances(grid_from(HAND_MAP), [[1, 1]])
