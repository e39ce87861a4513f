"""The benchmark's maze generator (``ucmar.envs.maps.wall_growth``): maps that pogema-toolbox
0.1.1's ``MazeGenerator`` made for the same seeds, the structure every wall-growing maze has,
and POGEMA's own placement on it."""

import numpy as np
import pytest
from pogema import GridConfig, pogema_v0

from ucmar.envs.maps import generate
from ucmar.envs.maps.wall_growth import MazeSettings, sample_maze_settings, wall_growth_obstacles

# made by pogema-toolbox 0.1.1 (MazeRangeSettings(width_min=17, width_max=21, height_min=17,
# height_max=21).sample(seed), then MazeGenerator.generate_maze) in a separate environment
TOOLBOX_MAZES = {
    2**32 + 3: """\
.....................
.........#####.......
.....................
.#.........#...###.#.
.#.........#.....#.#.
.#.#######.#####.#.#.
.........#.......#...
.#########...#####.#.
...#.#.#.............
.###.#.#.###.....###.
.........#.......#.#.
.#########.#####.#.#.
.......#.#.#...#.#...
.......#.#.#.#.#.#...
.......#.....#.#.....
...#####.#.###.#.....
.........#...........
.#########...........
.....................""",
    2**32 + 200007: """\
.................
.#####.#######.#.
...#...#.#.....#.
...#.###.###...#.
.................
.#.#######.#####.
.#.#.............
.#.###.#...#.#...
.......#.........
.#####.#.#####...
.#.....#.........
.#.###.#.#######.
.#...#...........
.#...#.###.#.#...
.....#...#.#.#...
.#######.#.#####.
.................""",
}


def as_grid(text: str) -> np.ndarray:
    return np.array([[c == "#" for c in row] for row in text.splitlines()])


@pytest.mark.parametrize("seed", sorted(TOOLBOX_MAZES))
def test_the_toolbox_makes_the_same_map_for_the_seed(seed):
    got = wall_growth_obstacles(sample_maze_settings(seed, 17, 21), seed)
    np.testing.assert_array_equal(got, as_grid(TOOLBOX_MAZES[seed]))
    inst = generate("benchmark_mazes", 8, seed, pad=False)
    np.testing.assert_array_equal(inst.obstacles, got)


def test_settings_cover_the_ranges_in_the_draw_order():
    draws = [sample_maze_settings(s, 17, 21) for s in range(300)]
    assert {d.width for d in draws} == {d.height for d in draws} == set(range(17, 22))
    assert {d.components for d in draws} == set(range(1, 9))
    assert all(0.0 <= d.density <= 1.0 and 0.75 <= d.go_straight <= 0.85 for d in draws)
    rng = np.random.default_rng(5)  # width is drawn first, then height
    assert (draws[5].width, draws[5].height) == (int(rng.integers(17, 22)), int(rng.integers(17, 22)))


@pytest.mark.parametrize("seed", range(12))
def test_walls_are_posts_and_the_links_between_them(seed):
    settings = sample_maze_settings(seed, 5, 21)
    grid = wall_growth_obstacles(settings, seed)
    h, w = grid.shape
    assert (h, w) == (2 * (settings.height // 2) + 1, 2 * (settings.width // 2) + 1)
    assert not grid[::2, ::2].any()  # cells at even (row, col) are never walls
    ringed = np.pad(grid, 1, constant_values=True)  # posts: even (row, col) of the ringed grid
    for r, c in zip(*np.nonzero(ringed)):
        if r % 2 == 0 and c % 2 == 1:  # a horizontal link: both posts beside it are walls
            assert ringed[r, c - 1] and ringed[r, c + 1]
        elif r % 2 == 1 and c % 2 == 0:
            assert ringed[r - 1, c] and ringed[r + 1, c]


def test_no_density_no_walls_and_one_step_walls_are_short():
    assert not wall_growth_obstacles(MazeSettings(17, 19, 0.0, 3, 0.8), 1).any()
    # one step per wall: every wall of the map is a post with at most one link
    grid = wall_growth_obstacles(MazeSettings(21, 21, 0.05, 1, 0.8), 2)
    ringed = np.pad(grid, 1, constant_values=True)
    links = ringed[1:-1:2, 2:-2:2].sum() + ringed[2:-2:2, 1:-1:2].sum()  # interior links
    # 23 * 23 * 0.05 // 1 = 26 walks of one step: at most 26 links
    assert 0 < links <= 26


def test_placement_is_pogemas_own_on_the_maze():
    seed, n = 2**32 + 3, 24
    inst = generate("benchmark_mazes", n, seed, pad=False)
    env = pogema_v0(GridConfig(map=inst.obstacles.astype(int).tolist(), num_agents=n, seed=seed,
                               obs_radius=5, on_target="nothing"))
    env.reset()
    grid = env.unwrapped.grid
    np.testing.assert_array_equal(inst.starts, np.array(grid.positions_xy) - 5)
    np.testing.assert_array_equal(inst.goals, np.array(grid.finishes_xy) - 5)
