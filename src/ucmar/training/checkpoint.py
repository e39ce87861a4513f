"""Atomic checkpoints that a killed run resumes from exactly.

A checkpoint holds the model, the optimiser, the iteration and frame counters, every RNG
(torch, numpy, python), the env's instance schedule (each slot's episode counter) and the
config that made it. Collection restarts from an env reset at every iteration
(``reset_at_each_iter``), so nothing else carries across iterations and a resumed run
repeats the uninterrupted one step for step.
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path

import numpy as np
import torch

CHECKPOINT_NAME = "checkpoint.pt"
FORMAT_VERSION = 1
# the config sections that must match for a checkpoint to be resumed or evaluated
MODEL_SECTIONS = ("comm", "model")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, or from another config."""


def save_checkpoint(path: str | Path, **state) -> None:
    """Write ``state`` to ``path`` atomically: a temporary file, then a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format_version": FORMAT_VERSION, "rng": rng_state(), **state}
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(payload, fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | Path) -> dict:
    """Read a checkpoint; :class:`CheckpointError` names the file if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # truncated, not a torch file, ...
        raise CheckpointError(f"{str(path)!r} is not a readable ucmar checkpoint "
                              f"({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{str(path)!r} is not a ucmar checkpoint of format "
                              f"version {FORMAT_VERSION}")
    return payload


def check_compatible(saved: dict, current: dict, sections=MODEL_SECTIONS, what="this run"):
    """Raise :class:`CheckpointError` listing the keys of ``sections`` that differ."""
    diffs = [f"{key}: checkpoint {a!r} != {what} {b!r}"
             for key, a, b in _diff({s: saved.get(s) for s in sections},
                                    {s: current.get(s) for s in sections})]
    if diffs:
        raise CheckpointError("the checkpoint was made with another config:\n  "
                              + "\n  ".join(diffs))


def _diff(a: dict, b: dict, prefix=""):
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            yield from _diff(x, y, f"{prefix}{key}.")
        elif x != y:
            yield f"{prefix}{key}", x, y


def rng_state() -> dict:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
            "python": random.getstate()}


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
