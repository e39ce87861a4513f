"""Hydra apps as commands: one error path, and a refused run that writes nothing.

Hydra creates the run folder before the app runs. :class:`NewFolderRecorder` (a Hydra
callback, ``hydra.callbacks`` in ``conf/config.yaml``) notes which folders of the run
directory did not exist yet; when the app refuses the run, :func:`remove_new_folders`
removes those that are still empty, so a refused run leaves no folder behind. Hydra's
``.hydra/`` record is not written by Hydra (``hydra.output_subdir: null``) but by the app
(:func:`write_hydra_record`), after every check passed and only where none exists, so an
existing run's record is never rewritten.
"""

from __future__ import annotations

import io
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from ucmar import run_files
from ucmar.cli import pop_debug
from ucmar.errors import EXIT_BAD_INPUT, EXIT_BUG, EXIT_IO


class _State:
    debug = False
    entered = False  # the task function was reached (Hydra composed the config)
    new_folders: list[Path] = []
    held: _HeldStderr | None = None


class NewFolderRecorder(Callback):
    """Records the folders of ``hydra.run.dir`` that do not exist before Hydra makes them,
    then makes them: a folder that cannot be made ends the command with one line and the
    I/O code 4 (Hydra would print its traceback and exit 1)."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        _make_run_folder("hydra.run.dir", Path(str(config.hydra.run.dir)))

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        _make_run_folder("hydra.sweep.dir", Path(str(config.hydra.sweep.dir)))


def _make_run_folder(key: str, path: Path) -> None:
    """Note the missing folders of ``path`` and make them; on ``OSError`` remove what was
    made, print ``error: <key>=<path> cannot be created: <reason>`` and exit 4 (with
    ``debug=true``: the error itself, with Hydra's traceback)."""
    _State.new_folders = _missing_folders(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        for folder in _State.new_folders:
            _remove_empty(folder)
        if _State.debug:
            raise
        print(f"error: {key}={path} cannot be created: {exc.strerror or exc}", file=sys.stderr)
        raise SystemExit(EXIT_IO) from None


def _missing_folders(path: Path) -> list[Path]:
    """``path`` and its ancestors that do not exist, deepest first."""
    path = path.absolute()
    missing = []
    while not path.exists() and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


def remove_new_folders() -> None:
    """Remove the still-empty folders this call created for its run (see module doc).

    In a multirun: the job's own folder if it is empty, and the sweep folder (with Hydra's
    ``multirun.yaml``) if this call created it and nothing else is in it yet."""
    runtime = Path(HydraConfig.get().runtime.output_dir).absolute()
    folders = list(_State.new_folders)
    if HydraConfig.get().mode.name == "MULTIRUN":
        _remove_empty(runtime)
        sweep = runtime.parent
        if folders and folders[0] == sweep and {p.name for p in sweep.iterdir()} == {
                "multirun.yaml"}:
            (sweep / "multirun.yaml").unlink()
        else:
            return
    elif not folders or folders[0] != runtime:
        return
    for folder in folders:
        if not _remove_empty(folder):
            break


def _remove_empty(folder: Path) -> bool:
    try:
        folder.rmdir()  # only an empty folder goes
    except OSError:
        return False
    return True


def write_hydra_record(run_dir: Path, cfg: DictConfig) -> None:
    """Write ``.hydra/{config,hydra,overrides}.yaml`` as Hydra would, unless they exist."""
    record = Path(run_dir) / run_files.HYDRA_DIR
    if record.exists():
        return
    record.mkdir(parents=True)
    hydra_cfg = HydraConfig.get()
    run_files.write_text(record / "config.yaml", OmegaConf.to_yaml(cfg))
    run_files.write_text(record / "hydra.yaml", OmegaConf.to_yaml({"hydra": hydra_cfg}))
    run_files.write_text(record / "overrides.yaml", OmegaConf.to_yaml(hydra_cfg.overrides.task))


def mark_entered() -> bool:
    """Called first by a task function: gives stderr back; returns the debug switch."""
    _State.entered = True
    if _State.held is not None:
        _State.held.release()
        sys.stderr = _State.held.real
    return _State.debug


def command(hydra_main: Callable[[], Any], argv: list[str] | None = None) -> None:
    """Run a ``@hydra.main`` function as a command.

    Takes the debug switch out of the arguments (Hydra would refuse it) and maps Hydra's
    own refusals of the command line (an unknown key, a value of the wrong type: Hydra
    prints them and exits 1 before the app starts) to one line and the bad-input code 2.
    """
    argv = sys.argv if argv is None else argv
    _State.debug, _State.entered = pop_debug(argv), False
    real = sys.stderr
    sys.stderr = _State.held = held = _HeldStderr(real)
    try:
        hydra_main()
    except SystemExit as exc:
        if exc.code == EXIT_BUG and not _State.entered and not _State.debug:
            print(f"error: {held.summary()}", file=real)
            raise SystemExit(EXIT_BAD_INPUT) from None
        held.release()
        raise
    finally:
        sys.stderr, _State.held = real, None
    held.release()


class _HeldStderr(io.TextIOBase):
    """Holds what is written to stderr until the task function starts (then passes it
    through), so that Hydra's several-line report of a bad override becomes one line."""

    def __init__(self, real):
        self.real, self.parts = real, []

    def write(self, text: str) -> int:
        if _State.entered:
            self.release()
            return self.real.write(text)
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        self.real.flush()

    def fileno(self) -> int:
        return self.real.fileno()

    def isatty(self) -> bool:
        return self.real.isatty()

    def release(self) -> None:
        if self.parts:
            self.real.write("".join(self.parts))
            self.parts = []

    def summary(self) -> str:
        """Hydra's report on one line: its sentences joined by ``; ``, an indented list
        (``Available options in 'comm':`` and the names below it) folded into
        ``name, name, ...``, without the config search path and the HYDRA_FULL_ERROR
        hint."""
        sentences: list[str] = []
        for line in "".join(self.parts).splitlines():
            if not line.strip() or "HYDRA_FULL_ERROR" in line:
                continue
            if line.startswith("Config search path"):
                break
            if line[:1].isspace() and sentences:  # an item of the list above
                sep = " " if sentences[-1].endswith(":") else ", "
                sentences[-1] += sep + line.strip()
            else:
                sentences.append(line.strip())
        return "; ".join(sentences) or "the command line could not be parsed"
