"""Atomic checkpoints that a killed run resumes from exactly.

A checkpoint holds the model, the optimiser, the iteration and frame counters, every RNG
(torch, numpy, python), the env's instance schedule (each slot's episode counter), the
config that made it and the precision it computed with. Collection restarts from an env
reset at every iteration (``reset_at_each_iter``), so nothing else carries across
iterations and a resumed run repeats the uninterrupted one step for step.

Only finite states are saved or loaded: :func:`save_checkpoint` refuses a state with a
NaN or infinite parameter or optimiser entry (:class:`~ucmar.errors.DivergedError`), and
:func:`load_checkpoint` refuses such a file (:class:`CheckpointError`).
"""

from __future__ import annotations

import io
import random
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from ucmar.config import as_dict
from ucmar.errors import BadInputError, DivergedError
from ucmar.run_files import CHECKPOINT, refuse_existing_run, write_bytes

CHECKPOINT_NAME = CHECKPOINT
FORMAT_VERSION = 1
# the config sections that must match for a checkpoint to be resumed or evaluated
MODEL_SECTIONS = ("comm", "model")
# ... and for a run to be resumed
RESUME_SECTIONS = ("env", "comm", "model", "algo", "seed")
# the keys of those that describe the machine, not the experiment: a resumed run may set them
# otherwise (algo.precision: the checkpoint records the precision it computed with, which
# `auto` keeps; ucmar.compute.resolve_precision)
MACHINE_KEYS = ("algo.precision",)
# the entries of a checkpoint that hold learned numbers
STATE_ENTRIES = ("policy", "optimiser")


class CheckpointError(BadInputError, RuntimeError):
    """A checkpoint is missing, unreadable, non-finite, or from another config."""


def non_finite_entries(state: dict, entries=STATE_ENTRIES) -> list[str]:
    """The dotted names of the floating-point tensors of ``state[entries]`` that hold a NaN
    or an infinity (``policy.encoder.0.weight``, ``optimiser.state.3.exp_avg``, ...)."""
    return [name for entry in entries if entry in state
            for name, t in _tensors(state[entry], entry)
            if t.is_floating_point() and not bool(torch.isfinite(t).all())]


def _tensors(obj, prefix: str) -> Iterator[tuple[str, torch.Tensor]]:
    if isinstance(obj, torch.Tensor):
        yield prefix, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _tensors(v, f"{prefix}.{k}")
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            yield from _tensors(v, f"{prefix}.{i}")


def save_checkpoint(path: str | Path, **state) -> None:
    """Write ``state`` to ``path`` atomically: a temporary file, then a rename.

    Raises :class:`~ucmar.errors.DivergedError` (writing nothing) when a parameter or an
    optimiser entry is not finite, and ``OSError`` naming ``path`` when the disk refuses;
    in both cases the previous checkpoint is left as it was.
    """
    path = Path(path)
    bad = non_finite_entries(state)
    if bad:
        raise DivergedError(f"refusing to save a checkpoint with non-finite values "
                            f"({', '.join(bad[:3])}{', ...' if len(bad) > 3 else ''}) to "
                            f"{str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format_version": FORMAT_VERSION, "rng": rng_state(), **state}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    write_bytes(path, buffer.getvalue())


def load_checkpoint(path: str | Path) -> dict:
    """Read a checkpoint; :class:`CheckpointError` names the file if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except OSError:
        raise
    except Exception as exc:  # truncated, not a torch file, ...
        raise CheckpointError(f"{str(path)!r} is not a readable ucmar checkpoint "
                              f"({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{str(path)!r} is not a ucmar checkpoint of format "
                              f"version {FORMAT_VERSION}")
    bad = non_finite_entries(payload)
    if bad:
        raise CheckpointError(f"{str(path)!r} holds non-finite values ({', '.join(bad[:3])}); "
                              "it cannot be resumed or evaluated")
    return payload


def check_compatible(saved: dict, current: dict, sections=MODEL_SECTIONS, what="this run",
                     exempt=()):
    """Raise :class:`CheckpointError` listing the keys of ``sections`` that differ, but for
    the dotted keys in ``exempt``."""
    diffs = [f"{key}: checkpoint {a!r} != {what} {b!r}"
             for key, a, b in _diff({s: saved.get(s) for s in sections},
                                    {s: current.get(s) for s in sections})
             if key not in exempt]
    if diffs:
        raise CheckpointError("the checkpoint was made with another config:\n  "
                              + "\n  ".join(diffs))


def resume_state(cfg) -> dict | None:
    """The checkpoint that ``cfg`` (an :class:`~ucmar.config.ExperimentConfig`) resumes,
    loaded and checked, or ``None`` for a fresh run: a folder holding a run is only resumed
    (:func:`~ucmar.run_files.refuse_existing_run`, a :class:`~ucmar.config.ConfigError`),
    and a resumed ``checkpoint.pt`` must be readable, finite (:func:`load_checkpoint`) and
    made by the same config (:func:`check_compatible` on :data:`RESUME_SECTIONS`). The one
    check of a run folder: ``ucmar.preflight`` and :func:`ucmar.training.loop.train` call it,
    and the loop takes the state it returned."""
    run_dir = Path(cfg.run_dir)
    refuse_existing_run(run_dir, cfg.resume)
    path = run_dir / CHECKPOINT_NAME
    if not (cfg.resume and path.is_file()):
        return None
    state = load_checkpoint(path)
    check_compatible(state["config"], as_dict(cfg), RESUME_SECTIONS, "the resumed run",
                     exempt=MACHINE_KEYS)
    return state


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
