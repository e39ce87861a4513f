"""Running the commands in-process (each subprocess costs seconds of imports)."""

import sys
from pathlib import Path

import pytest


class Outcome:
    def __init__(self, code, out, err):
        self.code, self.out, self.err = code, out, err

    @property
    def lines(self) -> list[str]:
        return [line for line in (self.out + self.err).splitlines() if line.strip()]


@pytest.fixture
def invoke(monkeypatch, capsys):
    """``invoke(command, args, cwd)``: run a command's entry function with ``sys.argv`` set,
    in ``cwd``; returns its exit code (0 on a normal return) and what it printed."""
    def run(command, args, cwd: Path) -> Outcome:
        monkeypatch.chdir(cwd)
        monkeypatch.setattr(sys, "argv", ["prog", *args])
        monkeypatch.delenv("UCMAR_DEBUG", raising=False)
        monkeypatch.setenv("HYDRA_FULL_ERROR", "0")
        capsys.readouterr()
        try:
            command()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        captured = capsys.readouterr()
        return Outcome(code, captured.out, captured.err)

    return run
