"""The message of a diverged training run, and its record ``diverged.json``.

When a loss, a gradient or a parameter becomes non-finite, training stops before the
weights are touched and before any checkpoint is written. The message says at which
iteration and why, which checkpoint really exists (or that none does), and, for a resumed
run that diverges at the iteration the run before it diverged at, that resuming replays
the same iterations exactly and will diverge there again.
"""

from __future__ import annotations

import json
from pathlib import Path

from ucmar import run_files
from ucmar.training.checkpoint import CheckpointError, load_checkpoint


class DivergenceReport:
    """Builds divergence messages for the run in ``run_dir`` resumed at ``start_iteration``
    (0 for a fresh run), and records each divergence in ``diverged.json``."""

    def __init__(self, run_dir: str | Path, start_iteration: int):
        self.run_dir = Path(run_dir)
        self.start_iteration = start_iteration
        self.previous = _read_json(self.run_dir / run_files.DIVERGED_JSON)

    def record(self, iteration: int, cause: str) -> str:
        """The message for a divergence at ``iteration``; writes ``diverged.json``."""
        checkpoint = self.run_dir / run_files.CHECKPOINT
        done = _checkpoint_iteration(checkpoint)
        if done is None:
            kept = f"no checkpoint exists (nothing was saved at {str(checkpoint)!r})"
        else:
            kept = (f"the last good checkpoint, after {done} iteration(s), is kept at "
                    f"{str(checkpoint)!r}")
        message = f"training diverged at iteration {iteration}: {cause}; {kept}"
        again = (self.start_iteration > 0 and isinstance(self.previous, dict)
                 and self.previous.get("iteration") == iteration)
        if again:
            message += (f"; the run diverged at iteration {iteration} before too: resuming "
                        "replays the same iterations exactly and diverges there again, so "
                        "start a new run with other settings (e.g. a lower algo.lr)")
        try:
            run_files.write_json(self.run_dir / run_files.DIVERGED_JSON, {
                "iteration": iteration, "cause": cause, "resumed_from": self.start_iteration,
                "checkpoint_iteration": done, "again": again})
        except OSError:  # the record is a courtesy; the message already says everything
            pass
        return message


def _checkpoint_iteration(path: Path) -> int | None:
    if not path.is_file():
        return None
    try:
        return int(load_checkpoint(path)["iteration"])
    except (CheckpointError, OSError, KeyError):
        return None


def _read_json(path: Path):
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None
