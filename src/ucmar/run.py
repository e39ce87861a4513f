"""``python -m ucmar.run``: train a strategy, evaluate it, write results and figures.

Hydra app; its config lives in ``ucmar/conf`` (``conf/`` in the repository). Examples::

    python -m ucmar.run                                   # ucmar, Random, 8 agents
    python -m ucmar.run +experiment=ic3net_warehouse
    python -m ucmar.run -m comm=none,always,ucmar env=random,warehouse seed=0,1,2

A run directory receives the files of :mod:`ucmar.run_files`: ``config.yaml``,
``metrics.csv``, ``checkpoint.pt``, ``eval_episodes.csv``, ``results.json``, ``policy.pt``
(the decentralised actor alone), ``figures/training_curves.png``, ``figures/map.png`` and
Hydra's record ``.hydra/``.

Every check runs before any work (:func:`ucmar.preflight.check_experiment`); a refused run
writes nothing and removes the folder Hydra made for it. Failures end in one line and an
exit code (:mod:`ucmar.errors`: 2 bad input, 3 diverged, 4 I/O); ``debug=true`` shows the
traceback. Resuming a finished run (``resume=true``) prints its results and rewrites
nothing.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ucmar import hydra_app
from ucmar.cli import run_command
from ucmar.config import ExperimentConfig, to_dataclass

ConfigStore.instance().store(name="base_config", node=ExperimentConfig)
# absolute, so that the app also finds it when called in-process (not as __main__)
CONF_DIR = str(Path(__file__).resolve().parent / "conf")


def compose_config(overrides: list[str]) -> ExperimentConfig:
    """The config that ``python -m ucmar.run OVERRIDES`` composes, without running it (for
    scripts such as ``benchmarks/``): Hydra's composition of ``conf/config.yaml`` with
    ``overrides``, as the dataclass."""
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            return to_dataclass(compose("config", overrides=list(overrides)))
    finally:
        GlobalHydra.instance().clear()


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(cfg: DictConfig) -> float:
    debug = hydra_app.mark_entered()
    from ucmar.preflight import check_experiment

    checked = run_command(lambda: check_experiment(cfg), debug=debug,
                          on_failure=hydra_app.remove_new_folders)

    def record_and_run() -> dict:
        from ucmar.pipeline import run_checked

        hydra_app.write_hydra_record(Path(HydraConfig.get().runtime.output_dir), cfg)
        return run_checked(checked)  # checked above, once: nothing is checked again

    results = run_command(record_and_run, debug=debug)
    return results["eval"]["success_rate"][0]


def command() -> None:
    """The command line's entry: ``python -m ucmar.run [overrides] [debug=true]``."""
    hydra_app.command(main)


if __name__ == "__main__":
    command()
