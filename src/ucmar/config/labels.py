"""The names of an env in file and folder names: :func:`env_name`, :func:`env_label`."""

from __future__ import annotations

from dataclasses import asdict

from ucmar.config.schema import EnvConfig


def env_name(env: EnvConfig | dict) -> str:
    """The family, with the map's name for the file family (``file-room-8x8``)."""
    env = asdict(env) if isinstance(env, EnvConfig) else env
    family = env.get("family", "?")
    map_name = (env.get("map_options") or {}).get("map_name")
    return f"file-{map_name}" if family == "file" and map_name else family


def env_label(env: EnvConfig | dict) -> str:
    """``<family>_n<N>`` (``file-<map_name>_n<N>`` for maps from a file): the name of an
    evaluation folder."""
    env = asdict(env) if isinstance(env, EnvConfig) else env
    return f"{env_name(env)}_n{env['num_agents']}"
