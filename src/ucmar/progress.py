"""Progress of a command's long phases: one tqdm bar per phase, named after it, with ETA.

The phases (:data:`PHASES`) are ``demonstrations`` (episodes planned, with the share the
planner solved), ``cloning`` (minibatches of the cloning epochs, with loss and accuracy),
``aggregation`` (the student's episodes of a data-aggregation round, with its share solved),
``training`` (frames), ``evaluation`` and ``benchmark`` (episodes). A bar's numbers also go
to a *sink*, ``sink(phase, numbers)``: the run's logger (:meth:`RunLogger.log_phase
<ucmar.training.logging.RunLogger.log_phase>`) mirrors them to wandb or TensorBoard.
``logger.progress=false`` turns the bars off; the sink still receives every update.
"""

from __future__ import annotations

from collections.abc import Callable

PHASES = ("demonstrations", "cloning", "aggregation", "training", "evaluation", "benchmark")

Sink = Callable[[str, dict], None]


class PhaseProgress:
    """A bar for ``phase`` over ``total`` units (``unit``), starting at ``initial``.

    :meth:`update` advances it by ``n`` units; the keyword numbers are shown beside the
    bar and, with ``report=True`` (the default), sent to ``sink``. Use it as a context
    manager, or call :meth:`close`.
    """

    def __init__(self, phase: str, total: float, *, unit: str, enabled: bool = True,
                 initial: float = 0, sink: Sink | None = None) -> None:
        if phase not in PHASES:
            raise ValueError(f"phase={phase!r} is not valid; expected one of {PHASES}")
        self.phase, self.sink = phase, sink
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=phase, unit=unit,
                             dynamic_ncols=True, leave=True, mininterval=0.5)

    def update(self, n: float = 1, *, report: bool = True, **numbers) -> None:
        if self._bar is not None:
            if numbers:
                self._bar.set_postfix({k: _short(v) for k, v in numbers.items()},
                                      refresh=False)
            self._bar.update(n)
        if report and self.sink is not None and numbers:
            self.sink(self.phase, dict(numbers))

    def set(self, value: float, **numbers) -> None:
        """Move the bar to ``value`` units (for counters kept elsewhere, e.g. frames)."""
        current = self._bar.n if self._bar is not None else 0
        self.update(value - current, **numbers)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> PhaseProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _short(value):
    return f"{value:.3g}" if isinstance(value, float) else value
