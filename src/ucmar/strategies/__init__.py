"""The strategy registry: a strategy name -> a function that builds its :class:`Policy`;
and :func:`build_teacher`, the strategy's part of the loss (the student gate's teacher).

A strategy is a YAML file in ``conf/comm/`` (its :class:`~ucmar.config.CommConfig`, read
by :func:`ucmar.config.comm_preset`) plus, at most, one small module. The seven
strategies of the paper (none, always, random, nearest, ic3net, tarmac, ucmar) and the
recurrent forms of IC3Net and TarMAC (ic3net_rnn, tarmac_rnn: their preset names the
paper's cell, ``comm.core``) differ only in their config, so they share
:func:`build_from_config`. A new strategy with a
module of its own registers a builder that hands the module to :func:`build_from_config`,
which puts it in the actor in place of the named one::

    from ucmar.strategies import register_strategy, build_from_config

    @register_strategy("mine")
    def build_mine(comm, model, obs_size, in_channels):
        return build_from_config(comm, model, obs_size, in_channels,
                                 messenger=MyMessenger(model.hidden, model.message_dim))

and ships ``conf/comm/mine.yaml`` with ``name: mine``. ``MyMessenger`` is a TensorDict
module reading ``z_obs`` (and the neighbour selector's keys) and writing ``message``
``(*B, N, message_dim)``; ``gate=`` takes a gate module the same way. ``obs_size`` and
``in_channels`` are the side ``S`` and channels ``C`` of the env's ``(C, S, S)`` view
(``env.core.observation_side`` / ``observation_channels``; from a config,
:func:`observation_shape`).

Training builds the policy and, beside it, the teacher the loss takes::

    policy = build_policy(comm, model, obs_size, in_channels)
    loss = UcmarLoss(policy.actor, policy.critic, teacher=build_teacher(comm, policy.parts),
                     value_network=policy.value)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tensordict.nn import TensorDictModuleBase

from ucmar.config import (
    OBSERVATION_CHANNELS,
    CommConfig,
    ConfigError,
    EnvConfig,
    ModelConfig,
    comm_preset,
    recurrent_cell,
)
from ucmar.losses.teacher import TeacherGateLoss
from ucmar.modules.actor import ActorParts, build_actor
from ucmar.modules.critic import ResidualQuantileCritic
from ucmar.modules.policy import Policy

StrategyBuilder = Callable[[CommConfig, ModelConfig, int, int], Policy]
_PAPER_CHANNELS = OBSERVATION_CHANNELS[EnvConfig.observation]  # the default env's C
STRATEGIES: dict[str, StrategyBuilder] = {}


def register_strategy(name: str) -> Callable[[StrategyBuilder], StrategyBuilder]:
    """Register ``builder(comm, model, obs_size, in_channels) -> Policy`` under ``name``."""

    def decorate(builder: StrategyBuilder) -> StrategyBuilder:
        if name in STRATEGIES:
            raise ValueError(f"strategy {name!r} is registered already")
        STRATEGIES[name] = builder
        return builder

    return decorate


def observation_shape(env: EnvConfig) -> tuple[int, int]:
    """``(in_channels, obs_size)``: the channels ``C`` and side ``S`` of the ``(C, S, S)``
    view the env of config ``env`` gives (``env.observation``, ``2 * obs_radius + 1``)."""
    return OBSERVATION_CHANNELS[env.observation], 2 * env.obs_radius + 1


def actor_kwargs(comm: CommConfig, model: ModelConfig, obs_size: int = 11,
                 in_channels: int = _PAPER_CHANNELS) -> dict[str, Any]:
    """The :func:`~ucmar.modules.actor.build_actor` arguments a config asks for."""
    sel = comm.selector
    return dict(messenger=comm.messenger, gate=comm.gate, gate_value=comm.gate_value,
                gate_p=comm.gate_p, tau_g=comm.tau_g, tau_exec=comm.tau_exec,
                gate_detach=comm.gate_detach,
                gate_mode=comm.gate_mode, gate_explore=comm.gate_explore,
                message_init=comm.message_init,
                relative_position=comm.relative_position,
                rounds=comm.rounds, radius=sel.radius,
                top_k=sel.top_k, distance=sel.distance, d=model.hidden,
                conv_channels=model.conv_channels, encoder_kind=model.encoder,
                message_dim=model.message_dim,
                recurrent=recurrent_cell(comm, model), obs_size=obs_size,
                in_channels=in_channels)


def build_strategy(name: str, **overrides: Any) -> ActorParts:
    """The actor of preset ``name`` (``conf/comm/{name}.yaml``) with the default model,
    ``overrides`` replacing :func:`~ucmar.modules.actor.build_actor` arguments (e.g.
    ``gate_p=0.25``, ``d=32``): for using the actors outside the training pipeline."""
    return build_actor(**{**actor_kwargs(comm_preset(name), ModelConfig()), **overrides})


def build_from_config(comm: CommConfig, model: ModelConfig, obs_size: int,
                      in_channels: int = _PAPER_CHANNELS, *,
                      messenger: TensorDictModuleBase | None = None,
                      gate: TensorDictModuleBase | None = None) -> Policy:
    """The generic builder: every option comes from the config; ``messenger`` and ``gate``
    (modules) replace the ones the config names (see the module docstring)."""
    parts = build_actor(**actor_kwargs(comm, model, obs_size, in_channels),
                        messenger_module=messenger,
                        gate_module=gate)
    critic = ResidualQuantileCritic(model.hidden, n_quantiles=model.quantiles,
                                    hidden=2 * model.hidden,
                                    centralised=model.centralised_critic,
                                    value_norm=model.value_norm)
    return Policy(parts, critic)


def build_teacher(comm: CommConfig, parts: ActorParts) -> TeacherGateLoss | None:
    """The teacher of a student gate (``comm.gate == "student"``) with the settings of
    ``comm.teacher``, on the actor's head and fusion (``parts``, ``Policy.parts``); None for
    the other gates. A part of the loss (``UcmarLoss(..., teacher=...)``), built beside the
    policy: it holds no parameters, so nothing of it is in a checkpoint."""
    if comm.gate != "student":
        return None
    settings = comm.teacher
    return TeacherGateLoss(parts.head, parts.fusion, target=settings.target, eps=settings.eps,
                           eta=settings.eta, percentile=settings.percentile,
                           class_balanced=settings.class_balanced)


# the paper's seven, the recurrent forms of IC3Net and TarMAC as in their own papers
# (their presets name the cell: comm.core), and ucmar with I2C's teacher (ucmar_kl)
for _name in ("none", "always", "random", "nearest", "ic3net", "tarmac", "ucmar",
              "ic3net_rnn", "tarmac_rnn", "ucmar_kl"):
    register_strategy(_name)(build_from_config)


def build_policy(comm: CommConfig, model: ModelConfig, obs_size: int,
                 in_channels: int = _PAPER_CHANNELS) -> Policy:
    """Build the policy of strategy ``comm.name`` (see :data:`STRATEGIES`) for ``(C, S, S)``
    observations, ``C = in_channels`` and ``S = obs_size``; an unknown name raises
    :class:`~ucmar.config.ConfigError` naming the registered ones."""
    if comm.name not in STRATEGIES:
        raise ConfigError(f"comm.name={comm.name!r} is not a registered strategy; expected "
                          f"one of {sorted(STRATEGIES)}")
    return STRATEGIES[comm.name](comm, model, obs_size, in_channels)


__all__ = ["STRATEGIES", "StrategyBuilder", "actor_kwargs", "build_from_config", "build_policy",
           "build_strategy", "build_teacher", "observation_shape", "register_strategy"]
