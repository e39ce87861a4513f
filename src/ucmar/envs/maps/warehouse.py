"""The ``warehouse`` family: a grid of shelf blocks between corridors, with free side margins.

``generate_warehouse(num_agents, seed, size=None, *, preset="default", shelf_width=None,
shelf_height=None, num_shelf_rows=None, num_shelf_cols=None, corridor_width=None,
side_margin=None)``: options left ``None`` come from the preset (:data:`WAREHOUSE_PRESETS`).

Layout, with ``sw, sh`` = shelf width/height, ``R, C`` = shelf rows/columns, ``c`` = corridor
width and ``m`` = side margin::

    height H = R * sh + (R + 1) * c
    width  W = 2 * m + C * sw + (C + 1) * c

Shelf ``(a, b)`` (``0 <= a < R``, ``0 <= b < C``) is the ``sh x sw`` obstacle block at rows
``c + a (sh + c)`` and columns ``m + c + b (sw + c)``. Corridors of width ``c`` separate
the shelves from each other and ring the shelf area; the ``m`` columns on the far left and
right are free side margins. Everything that is not a shelf is free and 4-connected.

Tasks, as in warehouse MAPF benchmarks (agents come from the loading area and go to
shelves): starts are drawn from the side margins (start pool, ``2 m H`` cells), goals from
the free cells 4-adjacent to a shelf (goal pool; never in a margin since ``c >= 1``). The
two pools are disjoint, so all ``2N`` cells are distinct. The layout is deterministic:
only the starts/goals depend on the seed.

Presets:

* ``"default"``: ``sw=6, sh=3, R=8, C=5, c=1, m=5`` -> 33 x 46 (the POGEMA benchmark's
  warehouse size), 330 start cells, 414 goal cells.
* ``"medium"``: ``sw=4, sh=2, R=3, C=3, c=1, m=2`` -> 10 x 20 (ucmar's CPU-budget default).
* ``"small"``: ``sw=3, sh=1, R=3, C=2, c=1, m=2`` -> 7 x 13, 28 start cells, 33 goal cells
  (fast tests).

``size`` is derived; passing it is allowed only if it equals ``(H, W)`` (or ``H`` when
``H == W``), otherwise a ValueError explains the formula.
"""

from __future__ import annotations

import numpy as np

from .common import MapInstance, check_int, check_seed, sample_starts_goals

__all__ = ["generate_warehouse", "warehouse_layout", "WAREHOUSE_PRESETS"]

WAREHOUSE_PRESETS: dict[str, dict[str, int]] = {
    "default": dict(shelf_width=6, shelf_height=3, num_shelf_rows=8, num_shelf_cols=5,
                    corridor_width=1, side_margin=5),
    "medium": dict(shelf_width=4, shelf_height=2, num_shelf_rows=3, num_shelf_cols=3,
                   corridor_width=1, side_margin=2),
    "small": dict(shelf_width=3, shelf_height=1, num_shelf_rows=3, num_shelf_cols=2,
                  corridor_width=1, side_margin=2),
}
_OPTION_NAMES = ("shelf_width", "shelf_height", "num_shelf_rows", "num_shelf_cols",
                 "corridor_width", "side_margin")


def warehouse_layout(shelf_width: int, shelf_height: int, num_shelf_rows: int,
                     num_shelf_cols: int, corridor_width: int, side_margin: int):
    """``(obstacles, start_mask, goal_mask)`` of a warehouse (see the module docstring)."""
    sw, sh = shelf_width, shelf_height
    nr, nc, c, m = num_shelf_rows, num_shelf_cols, corridor_width, side_margin
    h = nr * sh + (nr + 1) * c
    w = 2 * m + nc * sw + (nc + 1) * c
    obs = np.zeros((h, w), dtype=bool)
    for a in range(nr):
        r0 = c + a * (sh + c)
        for b in range(nc):
            c0 = m + c + b * (sw + c)
            obs[r0:r0 + sh, c0:c0 + sw] = True
    start_mask = np.zeros((h, w), dtype=bool)
    start_mask[:, :m] = True
    start_mask[:, w - m:] = True
    near = np.zeros((h, w), dtype=bool)
    near[1:, :] |= obs[:-1, :]
    near[:-1, :] |= obs[1:, :]
    near[:, 1:] |= obs[:, :-1]
    near[:, :-1] |= obs[:, 1:]
    goal_mask = near & ~obs & ~start_mask
    return obs, start_mask, goal_mask


def _resolve_options(preset, given: dict) -> dict[str, int]:
    if preset is None:
        preset = "default"
    if preset not in WAREHOUSE_PRESETS:
        raise ValueError(f"preset={preset!r} is not valid; expected one of "
                         f"{sorted(WAREHOUSE_PRESETS)}")
    opts = dict(WAREHOUSE_PRESETS[preset])
    for key, value in given.items():
        if value is not None:
            opts[key] = value
    for key in _OPTION_NAMES:
        opts[key] = check_int(key, opts[key], minimum=1, maximum=1024)
    return opts


def generate_warehouse(num_agents: int, seed: int, size=None, *, preset: str = "default",
                       shelf_width: int | None = None, shelf_height: int | None = None,
                       num_shelf_rows: int | None = None, num_shelf_cols: int | None = None,
                       corridor_width: int | None = None,
                       side_margin: int | None = None) -> MapInstance:
    """A warehouse with ``num_agents`` agents; see the module docstring for the layout."""
    n = check_int("num_agents", num_agents, minimum=1)
    seed = check_seed(seed)
    opts = _resolve_options(preset, dict(
        shelf_width=shelf_width, shelf_height=shelf_height, num_shelf_rows=num_shelf_rows,
        num_shelf_cols=num_shelf_cols, corridor_width=corridor_width, side_margin=side_margin))
    obs, start_mask, goal_mask = warehouse_layout(**opts)
    h, w = obs.shape
    if size is not None:
        wanted = tuple(size) if isinstance(size, tuple | list) else (size, size)
        if wanted != (h, w):
            raise ValueError(
                f"size={size!r} is not valid for a warehouse; its size is derived from the "
                f"options: height = num_shelf_rows*shelf_height + (num_shelf_rows+1)*corridor_width"
                f" = {h}, width = 2*side_margin + num_shelf_cols*shelf_width + "
                f"(num_shelf_cols+1)*corridor_width = {w}; expected size=None or {(h, w)}")
    n_start, n_goal = int(start_mask.sum()), int(goal_mask.sum())
    if n > min(n_start, n_goal):
        raise ValueError(f"num_agents={n} is too many for this warehouse ({h}x{w}): the start "
                         f"pool (side margins) has {n_start} cells and the goal pool (cells next "
                         f"to shelves) {n_goal}; expected num_agents <= {min(n_start, n_goal)}")
    rng = np.random.default_rng(seed)
    starts, goals = sample_starts_goals(obs, n, rng, start_pool=np.argwhere(start_mask),
                                        goal_pool=np.argwhere(goal_mask))
    tag = "sw{shelf_width}sh{shelf_height}r{num_shelf_rows}c{num_shelf_cols}" \
          "cw{corridor_width}m{side_margin}".format(**opts)
    name = f"warehouse-{h}x{w}-{tag}-n{n}-s{seed}"
    return MapInstance(obstacles=obs, starts=starts, goals=goals, name=name)
