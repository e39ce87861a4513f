"""The command line: a multirun end to end, offline wandb, and errors before any work."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ucmar.config import LoggerConfig
from ucmar.training import loop

TINY = ["env.size=8", "env.num_agents=3", "env.max_steps=16", "algo.total_frames=64",
        "algo.num_envs=2", "algo.rollout_steps=16", "algo.epochs=1", "algo.minibatches=2",
        "model.hidden=16", "model.conv_channels=8", "model.message_dim=16",
        "model.quantiles=4", "eval.episodes=2", "eval.num_envs=2", "eval.references=false",
        "logger=none", "num_threads=1"]


def run_cli(args, cwd):
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    return subprocess.run([sys.executable, "-m", "ucmar.run", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_multirun_writes_one_run_per_combination(tmp_path):
    out = run_cli(["-m", "comm=none,ucmar", "seed=0,1", f"hydra.sweep.dir={tmp_path}/sweep",
                   *TINY], cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    results = sorted((tmp_path / "sweep").glob("*/results.json"))
    assert len(results) == 4
    seen = {(json.loads(p.read_text())["strategy"], json.loads(p.read_text())["seed"])
            for p in results}
    assert seen == {("none", 0), ("none", 1), ("ucmar", 0), ("ucmar", 1)}


def test_bad_value_stops_the_cli_before_any_work(tmp_path):
    out = run_cli(["comm.selector.radius=-2", f"hydra.run.dir={tmp_path}/run", *TINY],
                  cwd=tmp_path)
    assert out.returncode == 2
    assert "comm.selector.radius=-2.0 is not valid" in out.stderr
    assert not (tmp_path / "run" / "metrics.csv").exists()


def test_wandb_offline_needs_no_login_or_network(tiny, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg = tiny(logger=LoggerConfig(backend="wandb", mode="offline", progress=False))
    loop.train(cfg)
    runs = list((Path(cfg.run_dir) / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and any(runs[0].glob("*.wandb"))
