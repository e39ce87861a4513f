"""Tiny untrained actors (random weights are enough: greedy actions are deterministic)."""

import pytest
import torch

from ucmar.integrations.export import export_policy
from ucmar.modules import hard_gates
from ucmar.strategies import build_strategy

# obs_radius 3; tiny_parts overwrites every weight, so the init only decides the random
# stream: PyTorch's init keeps the draws (and so the open/closed gates) the tests rely on
TINY = dict(d=16, conv_channels=8, message_dim=16, obs_size=7, message_init="default")


def tiny_parts(strategy: str, seed: int = 0, **overrides):
    """An actor with wide random weights, so that greedy actions and gates vary with the
    observation (the default init gives nearly constant logits)."""
    torch.manual_seed(seed)
    parts = build_strategy(strategy, **{**TINY, **overrides})
    with torch.no_grad():
        for p in parts.actor.parameters():
            p.normal_(0.0, 0.6)
    parts.actor.eval()
    return parts


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``strategy -> (parts, policy.pt path, policy.pt2 path)`` for ucmar and ic3net."""
    root = tmp_path_factory.mktemp("exported")
    out = {}
    for strategy in ("ucmar", "ic3net"):
        parts = tiny_parts(strategy)
        d = root / strategy
        d.mkdir()
        with hard_gates(parts.gate):
            torch.save(parts.actor, d / "policy.pt")
        export_policy(parts, d / "policy.pt2")
        out[strategy] = (parts, d / "policy.pt", d / "policy.pt2")
    return out


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """A real run directory from a tiny config (3 agents on 8x8 Random, obs_radius 3)."""
    from dataclasses import replace

    from helpers import tiny_config

    from ucmar.pipeline import run_experiment

    run_dir = tmp_path_factory.mktemp("tiny") / "comm=ucmar,env=random,seed=0"
    cfg = tiny_config(run_dir)
    cfg = replace(cfg, env=replace(cfg.env, obs_radius=3))
    cfg.algo.total_frames = 64
    run_experiment(cfg)
    return run_dir
