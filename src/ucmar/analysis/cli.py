"""The command line every analysis shares: ``key=value`` or ``--key value`` arguments."""

from __future__ import annotations

import argparse
import glob
import sys
from collections.abc import Sequence
from pathlib import Path

from ucmar.cli import ArgumentParser


def csv_list(text: str) -> list[str]:
    return [t.strip() for t in str(text).split(",") if t.strip()]


def int_list(text: str) -> list[int]:
    return [int(t) for t in csv_list(text)]


def boolean(text: str) -> bool:
    t = str(text).strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean (true/false)")


def make_parser(name: str, doc: str | None) -> argparse.ArgumentParser:
    """The options every analysis takes. Arguments are written ``key=value`` (as for the
    Hydra apps) or ``--key value``."""
    p = ArgumentParser(  # one-line usage errors, exit 2
        prog=f"python -m ucmar.analysis.{name}",
        description=(doc or "").strip().splitlines()[0] if doc else None,
        epilog="Arguments may be given as key=value (runs=multirun/reduced out=figs) or as "
               "--key value. runs= may repeat; each is a folder (searched recursively for "
               "run directories, i.e. folders holding results.json) or a glob.")
    p.add_argument("--runs", action="append", required=True,
                   help="folder(s) or glob(s) holding run directories")
    p.add_argument("--out", default=f"docs/results/{name}", help="output folder")
    return p


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None):
    argv = list(sys.argv[1:] if argv is None else argv)
    converted = []
    for a in argv:
        key = a.split("=", 1)[0]
        if not a.startswith("-") and "=" in a and key.isidentifier():
            converted.append(f"--{a}")
        else:
            converted.append(a)
    return parser.parse_args(converted)


def command_line(name: str, argv: Sequence[str] | None) -> list[str]:
    argv = list(sys.argv[1:] if argv is None else argv)
    return ["python", "-m", f"ucmar.analysis.{name}", *argv]


def run_folders(patterns: Sequence[str]) -> list[Path]:
    """The folders ``patterns`` name, in the order given: each pattern a folder or a glob
    (expanded here, sorted, so that ``runs='runs/learn/wh100k_*'`` needs no shell), each
    folder once. A pattern that names no folder is refused (``ValueError``, one line)."""
    found: dict[Path, None] = {}
    for pattern in patterns:
        matches = sorted(glob.glob(pattern)) if glob.has_magic(pattern) else [pattern]
        folders = [Path(m) for m in matches if Path(m).is_dir()]
        if not folders:
            raise ValueError(f"runs={pattern!r} is not valid: it names no folder")
        found.update(dict.fromkeys(folders))
    return list(found)


def check_choices(name: str, values: Sequence[str], choices: Sequence[str]) -> list[str]:
    """``values`` if each is one of ``choices``; otherwise ``ValueError`` naming the bad
    value and the valid ones."""
    for v in values:
        if v not in choices:
            raise ValueError(f"{name}={v!r} is not valid; expected one of {', '.join(choices)}")
    return list(values)


PLAIN_EPILOG = ("Arguments may be given as key=value or as --key value; a list is comma-"
                "separated (diff_metrics=ISR,CSR); runs= may repeat, each a run folder or a "
                "glob (quote it: runs='runs/learn/wh100k_*').")


def plain_parser(name: str, doc: str | None) -> ArgumentParser:
    """The parser of an analysis that prints its tables and writes no file: one-line usage
    errors (exit 2), ``key=value`` arguments through :func:`parse_args`."""
    return ArgumentParser(prog=f"python -m ucmar.analysis.{name}",
                          description=(doc or "").strip().splitlines()[0] if doc else None,
                          epilog=PLAIN_EPILOG)


def add_runs(parser: argparse.ArgumentParser) -> None:
    """``runs=``: run folders or globs, repeatable (``--runs a b`` works too)."""
    parser.add_argument("--runs", action="extend", nargs="+", required=True,
                        help="run folder(s) or glob(s)")


def float_list(text: str) -> list[float]:
    return [float(t) for t in csv_list(text)]


def checkpoint_folders(patterns: Sequence[str], checkpoint: str) -> list[Path]:
    """:func:`run_folders`, each of which must hold ``checkpoint`` (refused otherwise, in
    one line, before any run is read)."""
    runs = run_folders(patterns)
    for run in runs:
        if not (run / checkpoint).is_file():
            raise ValueError(f"runs={str(run)!r} is not valid: it holds no {checkpoint}")
    return runs
