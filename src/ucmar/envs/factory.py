"""The env of an :class:`~ucmar.config.EnvConfig`, and the transforms a policy needs."""

from __future__ import annotations

from dataclasses import asdict

from ucmar.config import EnvConfig
from ucmar.envs.pogema import PogemaEnv

# what building an env raises for a bad argument (the env and the map generators validate
# every argument and generate one instance at construction; a missing map file is OSError)
ENV_ARGUMENT_ERRORS = (ValueError, TypeError, KeyError, OSError)


def make_env_from_config(cfg: EnvConfig, *, num_envs: int | None, seed: int, split: str,
                         num_agents: int | None = None) -> PogemaEnv:
    """A :class:`PogemaEnv` from an :class:`~ucmar.config.EnvConfig`; ``num_agents``
    overrides the config's agent count (zero-shot scaling)."""
    return PogemaEnv(
        family=cfg.family, num_agents=num_agents or cfg.num_agents, size=cfg.size, seed=seed,
        max_steps=cfg.max_steps, on_target=cfg.on_target, collision_system=cfg.collision_system,
        obs_radius=cfg.obs_radius, batch_size=num_envs, split=split,
        reward=asdict(cfg.reward), observation=cfg.observation, **dict(cfg.map_options),
    )


def with_policy_transforms(env, core=None):
    """``env`` with what a recurrent core needs: TorchRL's ``InitTracker`` (``is_init``
    resets the state at episode starts) and a primer that zeroes ``hidden``. Unchanged when
    ``core`` is None."""
    if core is None:
        return env
    from torchrl.envs import Compose, InitTracker, TransformedEnv

    return TransformedEnv(env, Compose(InitTracker(), core.make_tensordict_primer(env.num_agents)))
