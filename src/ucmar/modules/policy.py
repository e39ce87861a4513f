"""The :class:`Policy`: everything a strategy trains, in one ``nn.Module``."""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torch import nn

from ucmar.modules.actor import ActorParts
from ucmar.modules.critic import ResidualQuantileCritic


class Policy(nn.Module):
    """Everything a strategy trains: the actor and the critic. ``parameters()`` covers both
    once.

    The student gate's teacher (Eq. 24-31) is not here: it is a part of the loss
    (``UcmarLoss(actor, critic, teacher=...)``), built beside the policy by
    :func:`ucmar.strategies.build_teacher`, and holds no parameters (it reads the actor's
    head and fusion), so the state dict is ``actor`` / ``critic`` / ``value`` as it always
    was: checkpoints written when the policy held the teacher load unchanged.

    Attributes:
        parts: the actor and its pieces (:class:`~ucmar.modules.actor.ActorParts`).
        actor: the decentralised ``ProbabilisticActor`` (what is executed and exported).
        critic: the residual quantile critic (Eq. 32-35), training only.
        value: ``trunk -> critic``, what GAE runs on observations.
    """

    def __init__(self, parts: ActorParts, critic: ResidualQuantileCritic):
        super().__init__()
        self.parts = parts
        self.actor = parts.actor
        self.critic = critic
        self.value = TensorDictSequential(parts.trunk, critic)

    def collection_policy(self) -> TensorDictSequential:
        """The actor, then the critic on the ``z_obs`` / ``z_fuse`` that the actor just
        computed: what training collects with. Each collected step then holds its
        ``state_value`` ``V_wc`` (and the critic's quantiles) from the parameters that
        acted, which :class:`~ucmar.losses.OnePassGAE` reuses instead of running the trunk
        again. The critic is deterministic and draws nothing, so the actions and the random
        stream are the bare actor's. A new wrapper on each call, not a registered
        submodule: the state dict stays ``actor`` / ``critic`` / ``value``."""
        return TensorDictSequential(self.actor, self.critic)
