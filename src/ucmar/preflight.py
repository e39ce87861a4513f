"""Every check of a training run, done before any work and before anything is written.

:func:`check_experiment` validates the config (ranges, choices, seeds, threads, finite
numbers: :func:`ucmar.config.validate`), the logger backend, the env arguments (by
building the env's first train and eval instances with
:func:`~ucmar.envs.factory.make_env_from_config`), the policy
(a registered strategy, built once) and the run
folder (a folder holding a run is only resumed; a resumed checkpoint must be readable,
finite and made by the same config). Each failure is a :class:`~ucmar.config.ConfigError`
or :class:`~ucmar.training.checkpoint.CheckpointError` (exit code 2).

These are the run's only checks: what :func:`check_experiment` returns (a
:class:`CheckedRun`, the config with the checkpoint it resumes, loaded once) goes to
:func:`ucmar.pipeline.run_checked` and :func:`ucmar.training.loop.train_checked`, which
check nothing again. The envs built here are validations, not handed on: they are the
cheapest env of each split (``num_envs=None``: one instance), while training and
evaluation build the envs of their own batch sizes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ucmar import run_files
from ucmar.config import (
    ConfigError,
    EnvConfig,
    ExperimentConfig,
    planned_iterations,
    to_dataclass,
    validate,
)
from ucmar.training.checkpoint import resume_state
from ucmar.training.logging import check_backend


@dataclass(frozen=True)
class CheckedRun:
    """A run that :func:`check_experiment` passed: its validated config and the checkpoint
    it resumes (``None``: a fresh run), loaded and checked once."""

    cfg: ExperimentConfig
    resumed: dict | None


def check_experiment(cfg) -> CheckedRun:
    """``cfg`` validated, with the checkpoint it resumes, or the first problem found."""
    cfg = validate(to_dataclass(cfg))
    check_backend(cfg.logger)
    check_env(cfg.env, train_seed=cfg.seed, eval_seed=cfg.eval.seed)
    check_demonstration_envs(cfg)
    check_policy(cfg)
    return CheckedRun(cfg, resume_state(cfg))  # the run folder, and the checkpoint resumed


def check_policy(cfg: ExperimentConfig) -> None:
    """Build the strategy's policy once (a registered ``comm.name``, parts that fit
    together); :class:`ConfigError` otherwise. Training seeds torch afterwards, so this
    draws nothing a run would see."""
    from ucmar.strategies import build_policy, observation_shape

    try:
        in_channels, side = observation_shape(cfg.env)
        build_policy(cfg.comm, cfg.model, side, in_channels)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"comm/model: {exc}") from exc


def check_env(env: EnvConfig, *, train_seed: int, eval_seed: int | None = None,
              name: str = "env") -> None:
    """Raise :class:`ConfigError` with the env's own message, after ``name``, if ``env``
    cannot be built: the env that training (and, with ``eval_seed``, evaluation) builds,
    whose construction validates every argument and generates the first instance of its
    split."""
    from ucmar.envs.factory import ENV_ARGUMENT_ERRORS, make_env_from_config

    try:
        make_env_from_config(env, num_envs=None, seed=train_seed, split="train")
        if eval_seed is not None:
            make_env_from_config(env, num_envs=None, seed=eval_seed, split="eval")
    except ENV_ARGUMENT_ERRORS as exc:
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise ConfigError(f"{name}: {text}") from exc


def check_demonstration_envs(cfg: ExperimentConfig) -> None:
    """:func:`check_env` of the env of every demonstration set and aggregation round that
    differs from ``env`` (its training split, where they are planned or played), named by
    its entry: each count of ``algo.imitation.agents``, each entry of
    ``algo.imitation.extra_sets`` and, with rounds, each count of
    ``algo.imitation.round_agents``. So a set whose maps cannot hold its agents is refused
    before any other set is planned."""
    from ucmar.training.imitation import at_count, in_family

    icfg = cfg.algo.imitation
    if not icfg.episodes:
        return
    named = [(f"algo.imitation.agents[{j}]", at_count(cfg, n).env)
             for j, n in enumerate(icfg.agents or [])]
    named += [(f"algo.imitation.extra_sets[{i}]",
               in_family(cfg, e["family"], e["agents"], e["episodes"]).env)
              for i, e in enumerate(icfg.extra_sets)]
    if icfg.rounds:
        named += [(f"algo.imitation.round_agents[{j}]", at_count(cfg, n).env)
                  for j, n in enumerate(icfg.round_agents or [])]
    for name, env in named:
        if env != cfg.env:
            check_env(env, train_seed=cfg.seed, name=f"{name}: env")


def finished_run_summary(run: CheckedRun) -> dict | None:
    """The ``results.json`` of a run that ``run`` resumes and that had finished (its
    checkpoint covers every iteration), else ``None``: such a run has nothing to redo."""
    cfg, resumed = run.cfg, run.resumed
    results = Path(cfg.run_dir) / run_files.RESULTS_JSON
    if resumed is None or not results.is_file():
        return None
    if resumed["iteration"] < planned_iterations(cfg.algo):
        return None
    with open(results) as fh:
        return json.load(fh)
