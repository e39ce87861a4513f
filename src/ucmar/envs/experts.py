"""The centralised planners that behaviour cloning imitates (``algo.imitation.expert``).

Every planner takes ``(instance, horizon, seed=, attempts=, following=)`` and returns a plan
with ``paths``, ``solved``, ``all_solved`` and ``actions()`` (POGEMA action ids, ``(N, T)``):

* ``prioritised``: :func:`ucmar.envs.prioritised_planning.plan_prioritised`, space-time A*
  around a reservation table, one agent at a time;
* ``lacam``: :func:`ucmar.envs.lacam.plan_lacam`, LaCAM's search over configurations with
  PIBT as its successor generator (falls back to PIBT's rollout if the search fails);
* ``pibt``: :func:`ucmar.envs.lacam.plan_pibt`, PIBT alone, one step at a time.

``lacam`` and ``pibt`` plan for ``collision_system="soft"`` only (they rely on following
moves); :func:`ucmar.config.validate` refuses them with another collision system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ucmar.config import EXPERTS
from ucmar.envs.lacam import plan_lacam, plan_pibt
from ucmar.envs.maps import MapInstance
from ucmar.envs.prioritised_planning import plan_prioritised

__all__ = ["EXPERT_PLANNERS", "Situation", "plan_expert"]

EXPERT_PLANNERS = {"prioritised": plan_prioritised, "lacam": plan_lacam, "pibt": plan_pibt}
assert tuple(EXPERT_PLANNERS) == EXPERTS, "config.EXPERTS and the planners disagree"


@dataclass(frozen=True)
class Situation:
    """A state of an instance mid-episode, as the planners read it: the map, every agent's
    cell now (``starts``, ``(N, 2)`` ``(row, col)``) and its goal. Unlike a
    :class:`~ucmar.envs.maps.MapInstance`, agents may already stand on their goals (what
    data aggregation asks the expert about: :mod:`ucmar.training.aggregation`)."""

    obstacles: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    name: str = ""


def plan_expert(expert: str, instance: MapInstance | Situation, horizon: int, *, seed: int = 0,
                attempts: int = 10, following: bool = True):
    """The plan of planner ``expert`` (a name of :data:`ucmar.config.EXPERTS`) for
    ``instance`` within ``horizon`` steps; a ValueError names a bad ``expert``."""
    if expert not in EXPERT_PLANNERS:
        raise ValueError(f"expert={expert!r} is not valid; expected one of {list(EXPERTS)}")
    return EXPERT_PLANNERS[expert](instance, horizon, seed=seed, attempts=attempts,
                                   following=following)
