"""``python -m ucmar.run``: train a strategy, evaluate it, write results and figures.

Hydra app; its config lives in ``ucmar/conf`` (``conf/`` in the repository). Examples::

    python -m ucmar.run                                   # ucmar, Random, 8 agents
    python -m ucmar.run +experiment=ic3net_warehouse
    python -m ucmar.run -m comm=none,always,ucmar env=random,warehouse seed=0,1,2

A run directory receives ``config.yaml``, ``metrics.csv``, ``checkpoint.pt``,
``eval_episodes.csv``, ``results.json``, ``policy.pt`` (the decentralised actor alone) and
``figures/training_curves.png``, ``figures/map.png``.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from ucmar.config import ConfigError, ExperimentConfig

ConfigStore.instance().store(name="base_config", node=ExperimentConfig)


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float:
    from ucmar.pipeline import run_experiment
    from ucmar.training.checkpoint import CheckpointError
    from ucmar.training.loop import NonFiniteLossError

    try:
        results = run_experiment(cfg)
    except (ConfigError, CheckpointError) as exc:  # bad input: nothing was started
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteLossError as exc:  # training diverged: the last good checkpoint is kept
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(3)
    return results["eval"]["success_rate"][0]


if __name__ == "__main__":
    main()
