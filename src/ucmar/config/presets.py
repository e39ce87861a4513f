"""The YAML presets of ``conf/`` read without Hydra: :func:`comm_preset` and
:func:`env_preset` merge a group file onto the defaults, as Hydra composes it."""

from __future__ import annotations

from pathlib import Path

import yaml

from ucmar.config.merge import _build
from ucmar.config.schema import CommConfig, EnvConfig, ExperimentConfig
from ucmar.config.validation import ConfigError

# src/ucmar/conf, next to this package (Hydra's config_path in ucmar.run and ucmar.evaluate)
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def _preset(group: str, name: str) -> dict:
    path = CONF_DIR / group / f"{name}.yaml"
    if not path.is_file():
        presets = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
        raise ConfigError(f"{group}={name!r} has no preset; expected one of {presets}")
    return yaml.safe_load(path.read_text()) or {}


def comm_preset(name: str) -> CommConfig:
    """The :class:`CommConfig` of strategy ``name``: ``conf/comm/{name}.yaml`` merged onto
    the defaults, as Hydra composes ``comm={name}`` (the files are the one place where each
    strategy's settings are written down)."""
    return _build(ExperimentConfig(), {"comm": _preset("comm", name)}).comm


def env_preset(name: str) -> EnvConfig:
    """The :class:`EnvConfig` of ``conf/env/{name}.yaml`` merged onto the defaults, as
    Hydra composes ``env={name}`` (``reward.gamma`` stays as written: null means the
    experiment's ``algo.gamma``, filled in by :func:`~ucmar.config.to_dataclass`)."""
    return _build(ExperimentConfig(), {"env": _preset("env", name)}).env
