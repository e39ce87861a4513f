"""Running the commands in-process (each subprocess costs seconds of imports)."""

import os
import sys
from pathlib import Path

import pytest

# a run of 2 iterations of 32 frames, 2 evaluation episodes, no references, no progress bar
TINY = ["env.size=8", "env.num_agents=3", "env.max_steps=16", "algo.total_frames=64",
        "algo.num_envs=2", "algo.rollout_steps=16", "algo.epochs=1", "algo.minibatches=2",
        "model.hidden=16", "model.conv_channels=8", "model.message_dim=16",
        "model.quantiles=4", "eval.episodes=2", "eval.num_envs=2", "eval.references=false",
        "logger=none", "num_threads=1", "checkpoint_every=1"]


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


def tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (relative path -> bytes), folders as ``b"<dir>"``."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames:
            out[str(Path(dirpath, name).relative_to(root))] = b"<dir>"
        for name in filenames:
            p = Path(dirpath, name)
            out[str(p.relative_to(root))] = p.read_bytes()
    return out
