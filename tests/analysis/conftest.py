"""Synthetic run directories with known numbers, and one real tiny trained run."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ucmar import run_files

EVAL_COLUMNS = ("success_rate", "episode_success", "sum_of_costs", "makespan", "collisions",
                "obstacle_bumps", "episode_length", "gate_rate", "messages_per_agent_step")

ENV = {"family": "random", "num_agents": 8, "size": 12, "max_steps": 64,
       "on_target": "finish", "collision_system": "priority", "obs_radius": 5,
       "reward": {"goal": 1.0, "step_cost": 0.0, "shaping": 0.1, "team": False},
       "map_options": {"density": 0.2}}


def _write_csv(path: Path, rows: list[dict]) -> None:
    """As a run writes its CSV files (ucmar.run_files: a NaN is ``nan``)."""
    run_files.write_csv(path, rows)


def write_run(root: Path, strategy: str, family: str, seed: int, episodes: dict,
              *, gate_p: float = 0.5, num_agents: int = 8, references: dict | None = None,
              training: list[dict] | None = None, name: str | None = None,
              env: dict | None = None) -> Path:
    """A run directory as ``python -m ucmar.run`` writes it: ``episodes`` maps a metric to
    its per-episode values (the strategy's rows of eval_episodes.csv), ``references`` a
    reference policy name to such a dict, ``training`` the rows of metrics.csv."""
    env = dict(env or ENV, family=family, num_agents=num_agents)
    if family != "random":
        env["map_options"] = {}
        env["size"] = None if family == "warehouse" else 13
        if family == "warehouse":
            env["map_options"] = {"preset": "medium"}
    d = root / (name or f"comm={strategy},comm.gate_p={gate_p},env={family},seed={seed}")
    d.mkdir(parents=True)
    cfg = {"env": env, "comm": {"name": strategy, "gate_p": gate_p}, "seed": seed,
           "eval": {"episodes": len(next(iter(episodes.values()))), "seed": 0}}
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    rows = []
    for policy, eps in {strategy: episodes, **(references or {})}.items():
        n = len(next(iter(eps.values())))
        for j in range(n):
            rows.append({"policy": policy, "episode": j, **{k: v[j] for k, v in eps.items()}})
    _write_csv(d / "eval_episodes.csv", rows)
    mean = {k: [sum(v) / len(v)] * 3 for k, v in episodes.items()}
    run_files.write_json(d / "results.json", {  # strict, as a run writes it: NaN as null
        "strategy": strategy, "env": env, "seed": seed, "eval_episodes": len(rows),
        "eval_seed": 0, "train_last": {}, "eval": mean, "references": {}})
    if training is not None:
        _write_csv(d / "metrics.csv", training)
    return d


@pytest.fixture
def make_run(tmp_path):
    root = tmp_path / "runs"

    def make(*args, **kwargs):
        return write_run(root, *args, **kwargs)

    make.root = root
    return make


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """A real run directory (train + held-out eval + results.json) from a tiny config:
    3 agents on an 8x8 Random map, obs_radius 5, ~2 s."""
    from helpers import tiny_config

    from ucmar.pipeline import run_experiment

    run_dir = tmp_path_factory.mktemp("tiny") / "comm=ucmar,env=random,seed=0"
    cfg = tiny_config(run_dir)
    cfg.algo.total_frames = 64
    run_experiment(cfg)
    return run_dir
