"""What the command-line tests share (importable: pytest puts tests/cli on sys.path)."""

import os
from pathlib import Path

# a run of 2 iterations of 32 frames, 2 evaluation episodes, no references, no progress bar
TINY = ["env.size=8", "env.num_agents=3", "env.max_steps=16", "algo.total_frames=64",
        "algo.num_envs=2", "algo.rollout_steps=16", "algo.epochs=1", "algo.minibatches=2",
        "model.hidden=16", "model.conv_channels=8", "model.message_dim=16",
        "model.quantiles=4", "eval.episodes=2", "eval.num_envs=2", "eval.references=false",
        "logger=none", "num_threads=1", "checkpoint_every=1"]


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
