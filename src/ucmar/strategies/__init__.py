"""The strategy registry: a strategy name -> a function that builds its :class:`Policy`.

A strategy is a YAML file in ``conf/comm/`` (its :class:`~ucmar.config.CommConfig`) plus,
at most, one small module. The seven strategies of the paper (none, always, random,
nearest, ic3net, tarmac, ucmar) differ only in their config, so they share
:func:`build_from_config`; a new strategy with a module of its own registers a builder::

    from ucmar.strategies import register_strategy, build_from_config

    @register_strategy("mine")
    def build_mine(comm, model, obs_size):
        policy = build_from_config(comm, model, obs_size)
        policy.parts.messenger = MyMessenger(...)   # or anything else
        return policy

and ships ``conf/comm/mine.yaml`` with ``name: mine``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from tensordict.nn import TensorDictSequential
from torch import nn

from ucmar.config import CommConfig, ModelConfig, to_dataclass
from ucmar.losses.teacher import TeacherGateLoss
from ucmar.modules.actor import ActorParts, build_actor
from ucmar.modules.critic import ResidualQuantileCritic


class Policy(nn.Module):
    """Everything a strategy trains: the actor, the critic and (for a student gate) the
    teacher. ``parameters()`` covers all of them once.

    Attributes:
        parts: the actor and its pieces (:class:`~ucmar.modules.actor.ActorParts`).
        actor: the decentralised ``ProbabilisticActor`` (what is executed and exported).
        critic: the residual quantile critic (Eq. 32-35), training only.
        teacher: the teacher path and gate loss (Eq. 24-31), or ``None``.
        value: ``trunk -> critic``, what GAE runs on observations.
    """

    def __init__(self, parts: ActorParts, critic: ResidualQuantileCritic,
                 teacher: TeacherGateLoss | None):
        super().__init__()
        self.parts = parts
        self.actor = parts.actor
        self.critic = critic
        self.teacher = teacher
        self.value = TensorDictSequential(parts.trunk, critic)


StrategyBuilder = Callable[[CommConfig, ModelConfig, int], Policy]
STRATEGIES: dict[str, StrategyBuilder] = {}


def register_strategy(name: str) -> Callable[[StrategyBuilder], StrategyBuilder]:
    """Register ``builder(comm, model, obs_size) -> Policy`` under ``name``."""

    def decorate(builder: StrategyBuilder) -> StrategyBuilder:
        if name in STRATEGIES:
            raise ValueError(f"strategy {name!r} is registered already")
        STRATEGIES[name] = builder
        return builder

    return decorate


COMM_CONFIG_DIR = Path(__file__).resolve().parent.parent / "conf" / "comm"


def comm_preset(name: str) -> CommConfig:
    """The :class:`CommConfig` of ``conf/comm/{name}.yaml``: the one place where each
    strategy's settings are written down (Hydra reads the same files)."""
    path = COMM_CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        presets = sorted(p.stem for p in COMM_CONFIG_DIR.glob("*.yaml"))
        raise ValueError(f"strategy {name!r} has no preset; expected one of {presets}")
    return to_dataclass({"comm": yaml.safe_load(path.read_text())}).comm


def actor_kwargs(comm: CommConfig, model: ModelConfig, obs_size: int = 11) -> dict[str, Any]:
    """The :func:`~ucmar.modules.actor.build_actor` arguments a config asks for."""
    sel = comm.selector
    return dict(messenger=comm.messenger, gate=comm.gate, gate_value=comm.gate_value,
                gate_p=comm.gate_p, tau_g=comm.tau_g, gate_detach=comm.gate_detach,
                rounds=comm.rounds, radius=sel.radius,
                top_k=sel.top_k, distance=sel.distance, d=model.hidden,
                conv_channels=model.conv_channels, encoder_kind=model.encoder,
                message_dim=model.message_dim,
                recurrent=model.recurrent, obs_size=obs_size)


def build_strategy(name: str, **overrides: Any) -> ActorParts:
    """The actor of preset ``name`` (``conf/comm/{name}.yaml``) with the default model,
    ``overrides`` replacing :func:`~ucmar.modules.actor.build_actor` arguments (e.g.
    ``gate_p=0.25``, ``d=32``): for using the actors outside the training pipeline."""
    return build_actor(**{**actor_kwargs(comm_preset(name), ModelConfig()), **overrides})


def build_from_config(comm: CommConfig, model: ModelConfig, obs_size: int) -> Policy:
    """The generic builder: every option comes from the config."""
    parts = build_actor(**actor_kwargs(comm, model, obs_size))
    critic = ResidualQuantileCritic(model.hidden, n_quantiles=model.quantiles,
                                    hidden=2 * model.hidden,
                                    centralised=model.centralised_critic)
    teacher = None
    if comm.gate == "student":
        t = comm.teacher
        teacher = TeacherGateLoss(parts.head, parts.fusion, target=t.target, eps=t.eps,
                                  eta=t.eta, percentile=t.percentile,
                                  class_balanced=t.class_balanced)
    return Policy(parts, critic, teacher)


for _name in ("none", "always", "random", "nearest", "ic3net", "tarmac", "ucmar"):
    register_strategy(_name)(build_from_config)


def build_policy(comm: CommConfig, model: ModelConfig, obs_size: int) -> Policy:
    """Build the policy of strategy ``comm.name`` (see :data:`STRATEGIES`)."""
    if comm.name not in STRATEGIES:
        raise ValueError(f"comm.name={comm.name!r} is not a registered strategy; expected "
                         f"one of {sorted(STRATEGIES)}")
    return STRATEGIES[comm.name](comm, model, obs_size)
