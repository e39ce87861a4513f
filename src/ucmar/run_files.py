"""The files of a run directory, and the one way they are written.

Names (relative to the run directory)::

    config.yaml          the validated experiment config
    metrics.csv          one row per training iteration
    imitation.csv        one row per behaviour-cloning epoch (only with algo.imitation)
    checkpoint.pt        the resumable training state (:mod:`ucmar.training.checkpoint`)
    results.json         the summary of the evaluation after training
    eval_episodes.csv    one row per (policy, held-out episode)
    policy.pt            the decentralised actor alone
    diverged.json        written only when training diverged: the iteration and the cause
    policy.pt2           the actor as a torch.export program (not for a recurrent actor)
    figures/map.png, figures/training_curves.png, figures/episode.gif
    (policy.pt, policy.pt2 and figures/ are written by :mod:`ucmar.integrations.run_outputs`)
    .hydra/              Hydra's record of the command (written once, by ``ucmar.run``)

Writing: every file is written atomically (:func:`write_bytes`): a temporary file
``<name>.<pid>.<random>.tmp`` beside it, then ``os.replace``. A failed write (disk full,
read-only folder, ...) removes the temporary file, leaves the previous version of the file
untouched and raises ``OSError`` naming the file. Files are created with mode ``0o666``
less the process umask, like any ``open(..., "w")``. :func:`remove_stale_temporaries`
deletes the temporary files a killed writer left behind.

NaN policy: JSON is strict (RFC 8259): a NaN or infinite number is written as ``null``
(tuples become lists, numpy and torch scalars plain numbers). CSV cells hold Python's
``repr`` of the value, so a NaN is ``nan`` and reads back with ``float()``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import secrets
from collections.abc import Iterable, Mapping
from pathlib import Path

from ucmar.config import ConfigError

CONFIG_YAML = "config.yaml"
METRICS_CSV = "metrics.csv"
IMITATION_CSV = "imitation.csv"
CHECKPOINT = "checkpoint.pt"
RESULTS_JSON = "results.json"
EVAL_EPISODES_CSV = "eval_episodes.csv"
POLICY = "policy.pt"
DIVERGED_JSON = "diverged.json"
EVAL_SUMMARY_JSON = "eval_summary.json"  # written by ucmar.evaluate in <run>/eval/<env>/
FIGURES = "figures"
MAP_PNG = f"{FIGURES}/map.png"
CURVES_PNG = f"{FIGURES}/training_curves.png"
HYDRA_DIR = ".hydra"
# the files a run writes itself (their temporaries are the ones cleaned up)
RUN_FILES = (CONFIG_YAML, METRICS_CSV, IMITATION_CSV, CHECKPOINT, RESULTS_JSON,
             EVAL_EPISODES_CSV, POLICY, DIVERGED_JSON)
# a folder holding any of these holds a run (training has started there)
RUN_MARKERS = (METRICS_CSV, CHECKPOINT, RESULTS_JSON)
_TMP_SUFFIX = ".tmp"


def is_finite(value) -> bool:
    """True for an ``int`` or ``float`` (not a bool) that is neither NaN nor infinite."""
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see the module docstring)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}{_TMP_SUFFIX}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        _unlink_quietly(tmp)
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    except BaseException:
        _unlink_quietly(tmp)
        raise


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def portable_path(path: str | Path) -> str:
    """``path`` as a run file records it: resolved, then relative to the working directory
    when it lies inside it (so that files committed from a checkout name no machine's
    absolute path), else absolute."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def jsonable(value):
    """``value`` with NaN/inf as ``None``, tuples as lists, numpy/torch scalars as numbers."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bool | str | int) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "item"):  # numpy / torch scalars
        return jsonable(value.item())
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_json(path: str | Path, data) -> None:
    """Strict JSON (NaN and infinity as ``null``), indented, written atomically."""
    write_text(path, json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")


def write_csv(path: str | Path, rows: Iterable[Mapping], columns: list[str] | None = None) -> None:
    """One row per mapping; ``columns`` default to every key in order of appearance."""
    rows = list(rows)
    if columns is None:
        columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO(newline="")
    writer = csv.DictWriter(buf, fieldnames=columns, restval="")
    writer.writeheader()
    writer.writerows(rows)
    write_text(path, buf.getvalue())


def remove_stale_temporaries(run_dir: str | Path) -> list[Path]:
    """Delete the temporary files of :data:`RUN_FILES` a killed writer left in ``run_dir``
    (``checkpoint.pt*.tmp``, ``metrics.csv*.tmp``, ...); returns what was deleted."""
    run_dir = Path(run_dir)
    removed = []
    for name in RUN_FILES:
        for tmp in run_dir.glob(f"{name}*{_TMP_SUFFIX}"):
            if tmp.is_file():
                tmp.unlink()
                removed.append(tmp)
    return removed


def holds_run(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` already holds a run's files."""
    return any((Path(run_dir) / name).exists() for name in RUN_MARKERS)


def _unlink_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:  # already gone, or the folder refuses: nothing more can be done
        pass


def refuse_existing_run(run_dir: Path, resume: bool) -> None:
    """:class:`ConfigError` when ``run_dir`` holds a run and ``resume`` is false."""
    if not resume and holds_run(run_dir):
        raise ConfigError(f"{str(run_dir)!r} already holds a run; resume=true continues it, "
                          "or choose another directory (hydra.run.dir=...)")
