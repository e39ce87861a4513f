"""The command line every analysis shares: ``key=value`` or ``--key value`` arguments."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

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
