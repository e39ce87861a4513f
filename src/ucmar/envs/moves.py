"""The one move table: POGEMA's actions as grid steps (numpy only).

``MOVES[a]`` is the ``(row, column)`` step of action ``a``: wait, up (row - 1), down
(row + 1), left (column - 1), right (column + 1), read from POGEMA's own
``GridConfig.MOVES`` so that the env, the planners, the guidance channels and the
information-limited A* cannot disagree with POGEMA. ``ACTION_STEPS`` is the same table as
a tuple of tuples, for the planners' dictionary look-ups.
"""

from __future__ import annotations

import numpy as np
from pogema import GridConfig

MOVES = np.array(GridConfig().MOVES, dtype=np.int64)  # (5, 2): wait, up, down, left, right
MOVES.setflags(write=False)
ACTION_STEPS = tuple(tuple(int(v) for v in step) for step in MOVES)
