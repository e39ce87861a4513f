"""What every command shares: the one error path, the debug switch, one-line usage errors.

The error path (:func:`run_command`): an expected failure (:mod:`ucmar.errors`: bad input,
divergence, an ``OSError``) prints ``error: <one line>`` on stderr and exits with its code;
anything else is a bug and keeps its traceback. ``debug=true`` (or ``--debug``) on the
command line, or ``UCMAR_DEBUG=1`` in the environment, shows the traceback of expected
failures too.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from ucmar.errors import BadInputError, exit_code, one_line

T = TypeVar("T")
DEBUG_ENV = "UCMAR_DEBUG"
_DEBUG_ARGS = {"debug=true": True, "debug=false": False, "--debug": True}


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` with a one-line error (``prog: error: ...; see --help``), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}; see --help\n")


def pop_debug(argv: list[str]) -> bool:
    """Remove the debug switch from ``argv`` (in place); whether debugging is on."""
    debug = os.environ.get(DEBUG_ENV, "").strip().lower() in ("1", "true", "yes")
    for arg in list(argv[1:]):
        if arg.strip().lower() in _DEBUG_ARGS:
            debug = _DEBUG_ARGS[arg.strip().lower()]
            argv.remove(arg)
    return debug


def run_command(fn: Callable[[], T], *, debug: bool = False,
                on_failure: Callable[[], None] | None = None) -> T:
    """``fn()``; an expected failure prints one line and exits with its code.

    ``on_failure`` runs first on any failure (e.g. removing a folder made for this call).
    """
    try:
        return fn()
    except Exception as exc:
        if on_failure is not None:
            on_failure()
        code = exit_code(exc)
        if code is None or debug:
            raise
        print(f"error: {one_line(exc)}", file=sys.stderr)
        raise SystemExit(code) from None


def command(main: Callable[[], Any], *,
            bad_input: tuple[type[Exception], ...] = ()) -> None:
    """Run a plain (argparse) command's ``main()`` with the debug switch and the error path;
    exceptions of ``bad_input`` count as bad input (exit 2) with their own message."""
    debug = pop_debug(sys.argv)

    def call():
        try:
            return main()
        except bad_input as exc:
            raise BadInputError(str(exc)) from exc

    run_command(call, debug=debug)
