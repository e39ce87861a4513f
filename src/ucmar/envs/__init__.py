"""POGEMA environments for TorchRL: :func:`make_env` (native, batched) and
:func:`make_pettingzoo_env` (a real ``pettingzoo.ParallelEnv``), and
:func:`make_env_from_config` (the env of an :class:`~ucmar.config.EnvConfig`)."""

from __future__ import annotations

_EXPORTS = {
    "make_env": "ucmar.envs.pogema",
    "PogemaEnv": "ucmar.envs.pogema",
    "RewardConfig": "ucmar.config",
    "make_env_from_config": "ucmar.envs.factory",
    "with_policy_transforms": "ucmar.envs.factory",
    "episode_seed": "ucmar.envs.pogema",
    "make_pettingzoo_env": "ucmar.envs.pettingzoo",
    "PogemaParallelEnv": "ucmar.envs.pettingzoo",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):  # lazy, so that importing ucmar.envs.maps stays light
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'ucmar.envs' has no attribute {name!r}")
