"""Typed configuration: the dataclasses are the one source of every default.

One job per file; every name is re-exported here (``from ucmar.config import ...``):

- ``options.py``: the valid values of every option with a fixed set (:data:`CHOICES`,
  :data:`MAP_FAMILY_NAMES`, and the tuples the modules, the env and the analyses import);
- ``schema.py``: the dataclasses, :class:`ExperimentConfig` and its groups, with their
  defaults;
- ``resolve.py``: the values another value decides (:func:`recurrent_cell`,
  :func:`resolve_shaping_gamma`);
- ``merge.py``: :func:`to_dataclass` (a Hydra config or a dict onto the schema),
  :func:`as_dict`;
- ``presets.py``: :data:`CONF_DIR` (``src/ucmar/conf``), :func:`comm_preset`,
  :func:`env_preset` (a YAML preset as Hydra composes it);
- ``labels.py``: :func:`env_name`, :func:`env_label`;
- ``validation.py``: :func:`validate` and :class:`ConfigError`, and the config arithmetic
  the loop shares with it (:func:`sequence_length`, :func:`planned_iterations`).

The package imports neither torch, nor ``ucmar.envs``, nor the strategy registry: strategy
names are checked where strategies are built (:func:`ucmar.strategies.build_policy`).
``docs/configuration.md`` is the reference of every field.
"""

from __future__ import annotations

from ucmar.config.labels import env_label, env_name
from ucmar.config.merge import as_dict, to_dataclass
from ucmar.config.options import (
    CHOICES,
    COLLISION_SYSTEMS,
    DISTANCES,
    ENCODERS,
    EXPERTS,
    GATE_MODES,
    GATES,
    IMITATION_GATE_SCORES,
    LOCAL_SHIELDS,
    LOGGER_BACKENDS,
    LOGGER_MODES,
    MAP_FAMILY_NAMES,
    MESSAGE_INITS,
    MESSENGERS,
    OBSERVATION_CHANNELS,
    OBSERVATIONS,
    ON_TARGET,
    PRECISION_OPTIONS,
    PRECISIONS,
    PRIORITY_OFF_GOAL_STEPS,
    PRIORITY_START_DISTANCES,
    RECURRENT_CELLS,
    SCHEDULES,
    SHIELDS,
    SWAP_SHIELDS,
    TEACHER_TARGETS,
)
from ucmar.config.presets import CONF_DIR, comm_preset, env_preset
from ucmar.config.resolve import recurrent_cell, resolve_recurrent_cell, resolve_shaping_gamma
from ucmar.config.schema import (
    AlgoConfig,
    CommConfig,
    EnvConfig,
    EvalConfig,
    ExperimentConfig,
    ImitationConfig,
    LoggerConfig,
    ModelConfig,
    RewardConfig,
    SelectorConfig,
    TeacherConfig,
)
from ucmar.config.validation import (
    ConfigError,
    check_horizon,
    check_seeds_threads_and_finite,
    check_sequences,
    check_shield,
    planned_iterations,
    sequence_length,
    validate,
)

__all__ = [
    "CHOICES",
    "COLLISION_SYSTEMS",
    "CONF_DIR",
    "DISTANCES",
    "ENCODERS",
    "EXPERTS",
    "GATES",
    "GATE_MODES",
    "IMITATION_GATE_SCORES",
    "LOCAL_SHIELDS",
    "LOGGER_BACKENDS",
    "LOGGER_MODES",
    "MAP_FAMILY_NAMES",
    "MESSAGE_INITS",
    "MESSENGERS",
    "OBSERVATIONS",
    "OBSERVATION_CHANNELS",
    "ON_TARGET",
    "PRECISIONS",
    "PRECISION_OPTIONS",
    "PRIORITY_OFF_GOAL_STEPS",
    "PRIORITY_START_DISTANCES",
    "RECURRENT_CELLS",
    "SCHEDULES",
    "SHIELDS",
    "SWAP_SHIELDS",
    "TEACHER_TARGETS",
    "AlgoConfig",
    "CommConfig",
    "ConfigError",
    "EnvConfig",
    "EvalConfig",
    "ExperimentConfig",
    "ImitationConfig",
    "LoggerConfig",
    "ModelConfig",
    "RewardConfig",
    "SelectorConfig",
    "TeacherConfig",
    "as_dict",
    "check_horizon",
    "check_seeds_threads_and_finite",
    "check_sequences",
    "check_shield",
    "comm_preset",
    "env_label",
    "env_name",
    "env_preset",
    "planned_iterations",
    "recurrent_cell",
    "resolve_recurrent_cell",
    "resolve_shaping_gamma",
    "sequence_length",
    "to_dataclass",
    "validate",
]
