"""Check env arguments before any work, by building what the env itself would build.

:func:`check_env_arguments` constructs the env's core (:class:`~ucmar.envs.pogema.PogemaBatch`,
which validates every argument and generates one instance) once per split, so a bad
family, size, map option, preset, map file or agent count fails here with the env's own
message, before a run folder is written to or a network is built.
"""

from __future__ import annotations

from ucmar.envs.pogema import PogemaBatch

SPLITS = ("train", "eval")
# what the env and the map generators raise for a bad argument (a missing map file too)
ENV_ARGUMENT_ERRORS = (ValueError, TypeError, KeyError, OSError)


def check_env_arguments(*, family, num_agents, size, max_steps, on_target, collision_system,
                        obs_radius, reward: dict, map_options: dict, seed: int,
                        splits=SPLITS) -> None:
    """Raise the env's own exception (one of :data:`ENV_ARGUMENT_ERRORS`) for a bad argument.

    One instance per split is generated with ``seed`` (the first episode of slot 0), the
    instances that training and evaluation meet first.
    """
    for split in splits:
        PogemaBatch(family, num_agents, size, seed, max_steps, on_target, collision_system,
                    obs_radius, 1, dict(reward), split, **dict(map_options))
