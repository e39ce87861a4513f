"""Schedules of the learning rate and the entropy weight over a run (issue 11's levers),
and of the cloning learning rate over the cloning's minibatches (``algo.imitation.lr_schedule``:
there an "iteration" is a minibatch).

A schedule maps the run's progress, the fraction ``p = iteration / iterations`` of its
planned iterations done when an iteration starts, to a multiplier of the configured value:

- ``constant``: ``1`` (the default, the behaviour before the schedules existed);
- ``linear``: ``1 - p``, from the full value at the first iteration to ``1 / iterations`` of
  it at the last (MAPPO's linear learning-rate decay, Yu et al. 2022).

The multiplier depends only on the iteration, so a resumed run follows the same schedule as
an uninterrupted one.
"""

from __future__ import annotations

from ucmar.config import SCHEDULES


def schedule_factor(kind: str, iteration: int, iterations: int) -> float:
    """The multiplier of schedule ``kind`` at the start of ``iteration`` (0-based) of a run
    of ``iterations`` iterations."""
    if kind not in SCHEDULES:
        raise ValueError(f"schedule {kind!r} is not valid; expected one of {SCHEDULES}")
    if kind == "linear":
        return 1.0 - iteration / iterations
    return 1.0
