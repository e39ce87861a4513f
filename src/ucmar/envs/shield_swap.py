"""PIBT's swap operation for the collision shield, read from the agents' views.

Two agents that must pass each other in a corridor one cell wide livelock under plain PIBT:
the one behind pushes the other ahead of it, deeper into the corridor, step after step.
PIBT's swap operation (Okumura 2023; :mod:`ucmar.envs.pibt_swap`, which the planners of
:mod:`ucmar.envs.lacam` use too) detects the case and turns the push into a pull: the agent
steps *back* and the other follows it into the cell it leaves, until the two reach a cell
where one can step aside.

The test walks single file along the corridor and asks, at each cell, whether a move takes
an agent nearer to its goal. The planners read that off shortest-path distances; here it is
read off the views, so that the shield needs nothing the agents do not have:

* the walls of a cell, from the obstacles channel of any agent's view that holds it (a
  cell no view holds counts as a wall: mostly it lies beyond the map's edge, which POGEMA
  draws as walls; on 128 validation maps at 64 agents counting it as free changed no
  episode's outcome);
* whether the move from cell ``a`` into the adjacent cell ``b`` takes agent ``i`` nearer to
  its goal, from agent ``i``'s own guidance channels (``env.observation=guided``: 1 where
  that move enters a cell nearer to the goal by the static map) at ``a``, when ``a`` lies
  in ``i``'s view (otherwise: not nearer, so again no swap).

In the local shield (:func:`~ucmar.envs.collision_shield.local_shield_actions`) the agents
that take part in one agent's step are those of its view; what the test reads of them is
their guidance bits at a few cells of the shared view and the walls there, one round of
messages within the view, and the walls of the static map, which the guidance channels
already presuppose an agent knows.

numpy and the standard library only.
"""

from __future__ import annotations

import numpy as np

from ucmar.envs.moves import ACTION_STEPS
from ucmar.envs.pibt_swap import CorridorSwap

__all__ = ["SwapView", "step_action", "swap_order"]

_ACTION_OF_STEP = {step: a for a, step in enumerate(ACTION_STEPS)}
_UNSEEN, _FREE, _WALL = -1, 0, 1


class SwapView(CorridorSwap):
    """What the swap test (:class:`~ucmar.envs.pibt_swap.CorridorSwap`) reads of one
    instance: walls and the agents' guidance bits from their ``(N, S, S)`` ``walls`` and
    ``(N, 4, S, S)`` ``guidance`` views (moves up, down, left, right), centred on
    ``positions`` ``(N, 2)``; ``goals`` ``(N, 2)``. Cells are ``(row, col)`` tuples, as in
    the shield's PIBT step, whose occupants :meth:`bind` gives."""

    def __init__(self, positions: np.ndarray, walls: np.ndarray, guidance: np.ndarray,
                 goals: np.ndarray):
        self._positions_array = np.asarray(positions, dtype=np.int64)
        self._walls = walls
        self.radius = np.shape(walls)[-1] // 2
        self._positions = [tuple(p) for p in self._positions_array.tolist()]
        self._guidance = np.asarray(guidance) > 0.5  # (N, 4, S, S)
        self._guidance_lists: dict[int, list] = {}  # agent -> its bits, as read
        self.goals = [tuple(g) for g in np.asarray(goals, dtype=np.int64).tolist()]
        self._grid: list[list[int]] | None = None  # drawn from the views at the first look
        self._neighbours: dict[tuple[int, int], list[tuple[int, int]]] = {}  # the walls' cache
        self.swap_walk_limit = 4 * (2 * self.radius + 1) ** 2
        self.bind({}, {})

    def _draw(self) -> None:
        """The walls of every view on one grid that covers them all (most steps of an
        episode need no swap test, so this waits for the first)."""
        positions, r = self._positions_array, self.radius
        origin = positions.min(0) - r  # (2,) the grid's top-left cell
        size = positions.max(0) + r - origin + 1
        grid = np.full(tuple(size), _UNSEEN, dtype=np.int8)
        for (row, col), view in zip((positions - origin).tolist(), np.asarray(self._walls) > 0.5):
            grid[row - r: row + r + 1, col - r: col + r + 1] = view
        self._grid = grid.tolist()
        self._origin = (int(origin[0]), int(origin[1]))
        self._size = (int(size[0]), int(size[1]))

    def free(self, cell: tuple[int, int]) -> bool:
        """Whether ``cell`` is free of walls (False where no view holds it)."""
        if self._grid is None:
            self._draw()
        row, col = cell[0] - self._origin[0], cell[1] - self._origin[1]
        if not (0 <= row < self._size[0] and 0 <= col < self._size[1]):
            return False
        return self._grid[row][col] == _FREE

    def neighbours(self, cell: tuple[int, int]) -> list[tuple[int, int]]:
        """The free cells one move from ``cell``, in POGEMA's move order."""
        out = self._neighbours.get(cell)
        if out is None:
            out = self._neighbours[cell] = [
                u for u in ((cell[0] + dr, cell[1] + dc) for dr, dc in ACTION_STEPS[1:])
                if self.free(u)]
        return out

    def nearer(self, agent: int, a: tuple[int, int], b: tuple[int, int]) -> bool:
        """Whether the move from ``a`` into the adjacent ``b`` takes ``agent`` nearer to
        its goal, by its own guidance at ``a``; False where ``a`` is outside its view."""
        r = self.radius
        row, col = self._positions[agent]
        vr, vc = a[0] - row + r, a[1] - col + r
        if not (0 <= vr <= 2 * r and 0 <= vc <= 2 * r):
            return False
        move = _ACTION_OF_STEP[(b[0] - a[0], b[1] - a[1])]
        bits = self._guidance_lists.get(agent)
        if bits is None:
            bits = self._guidance_lists[agent] = self._guidance[agent].tolist()
        return bits[move - 1][vr][vc]

    # --- the PIBT step that asks: who stands where, whose move is fixed
    def bind(self, occupant: dict, chosen: dict) -> SwapView:
        """Read the step's ``occupant`` (cell -> agent standing there) and ``chosen``
        (agent -> its fixed action) from now on; returns itself."""
        self._occupant, self._chosen = occupant, chosen
        return self

    def occupant(self, cell: tuple[int, int]) -> int:
        return self._occupant.get(cell, -1)

    def decided(self, agent: int) -> bool:
        return agent in self._chosen

    def goal(self, agent: int) -> tuple[int, int]:
        return self.goals[agent]


def swap_order(options: list[int]) -> list[int]:
    """An agent's options when it pulls its partner: its other moves, least preferred
    first, then waiting, then its first choice (the planners' order reversed: farthest
    cell first)."""
    first, rest = options[0], [a for a in options[1:] if a != 0]
    tail = [0] if 0 in options and first != 0 else []
    return rest[::-1] + tail + [first]


def step_action(a: tuple[int, int], b: tuple[int, int]) -> int:
    """The action that moves from ``a`` into the adjacent (or same) cell ``b``."""
    return _ACTION_OF_STEP[(b[0] - a[0], b[1] - a[1])]
