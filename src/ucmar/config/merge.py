"""Building an :class:`~ucmar.config.ExperimentConfig` from a Hydra config or a plain dict
(the merge Hydra does onto the schema), and back to a dict."""

from __future__ import annotations

from dataclasses import asdict, fields, is_dataclass, replace

from omegaconf import DictConfig, OmegaConf

from ucmar.config.resolve import resolve_recurrent_cell, resolve_shaping_gamma
from ucmar.config.schema import ExperimentConfig
from ucmar.config.validation import ConfigError


def to_dataclass(cfg: DictConfig | dict | ExperimentConfig) -> ExperimentConfig:
    """An :class:`ExperimentConfig` from a Hydra/OmegaConf config or a plain dict, with
    ``env.reward.gamma`` and ``model.recurrent`` filled in where they are null and another
    value decides them (:func:`resolve_shaping_gamma`, :func:`resolve_recurrent_cell`)."""
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    if not isinstance(cfg, ExperimentConfig):
        cfg = _build(ExperimentConfig(), cfg)
    return resolve_recurrent_cell(resolve_shaping_gamma(cfg))


def _build(default, data: dict):
    """``default`` (a dataclass instance) with the values of ``data``, nested dicts merged
    onto the nested defaults: the merge Hydra does onto the schema."""
    known = {f.name for f in fields(default)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown config key(s) {unknown} in {type(default).__name__}; "
                          f"valid keys: {sorted(known)}")
    changes = {}
    for name, value in data.items():
        current = getattr(default, name)
        nested = is_dataclass(current) and isinstance(value, dict)
        changes[name] = _build(current, value) if nested else value
    return replace(default, **changes)


def as_dict(cfg: ExperimentConfig) -> dict:
    return asdict(cfg)
