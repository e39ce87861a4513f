"""The :class:`Policy`: everything a strategy trains, in one ``nn.Module``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torch import nn

from ucmar.modules.actor import ActorParts
from ucmar.modules.critic import ResidualQuantileCritic

if TYPE_CHECKING:  # the teacher is a loss; modules do not import ucmar.losses at run time
    from ucmar.losses.teacher import TeacherGateLoss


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
