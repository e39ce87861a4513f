"""The classes of expected failure and the exit code of each (``docs/configuration.md``).

Every command ends an expected failure with one line and one of these codes
(:func:`ucmar.cli.run_command`); anything else is a bug and keeps its traceback.

========  ====================================================================
code      meaning
========  ====================================================================
0         success
1         a bug (a traceback; Hydra's own refusal of an override is mapped to 2)
2         bad input: a config value, an env argument, a checkpoint, a run folder
3         training diverged (a non-finite loss, gradient or parameter)
4         I/O: a file could not be read or written (the file and the OS error)
========  ====================================================================
"""

from __future__ import annotations

EXIT_BUG = 1
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_IO = 4


class UcmarError(Exception):
    """An expected failure; ``exit_code`` is what the command line exits with."""

    exit_code = EXIT_BUG


class BadInputError(UcmarError, ValueError):
    """A value given by the user is not valid (nothing was started)."""

    exit_code = EXIT_BAD_INPUT


class DivergedError(UcmarError, RuntimeError):
    """Training produced a non-finite number; no bad checkpoint was saved."""

    exit_code = EXIT_DIVERGED


def exit_code(exc: BaseException) -> int | None:
    """The exit code of an expected failure, ``None`` for a bug."""
    if isinstance(exc, UcmarError):
        return exc.exit_code
    if isinstance(exc, OSError):
        return EXIT_IO
    return None


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line; an ``OSError`` names its file and the OS error."""
    if isinstance(exc, OSError) and not isinstance(exc, UcmarError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename else ""
        text = f"{where}{exc.strerror}"
    else:
        text = str(exc)
    return "; ".join(part.strip() for part in text.splitlines() if part.strip())
