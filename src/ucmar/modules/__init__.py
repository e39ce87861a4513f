"""ucmar's actor and critic pieces as TensorDict modules (see docs/components.md).

Every module reads and writes the keys of :mod:`ucmar.keys` (overridable with
``in_keys``/``out_keys``), accepts any leading batch dims, and keeps agents on dim -2 of
per-agent features.
"""

from ucmar.modules.actor import ActorParts, build_actor
from ucmar.modules.critic import ResidualQuantileCritic, quantile_mad, quantile_range
from ucmar.modules.encoder import ObservationEncoder
from ucmar.modules.fusion import MessageFusion
from ucmar.modules.gates import (
    ConstantGate,
    IC3NetGate,
    RandomGate,
    StudentGate,
    execution_mode,
    hard_gates,
)
from ucmar.modules.heads import PolicyHead, sampling_temperature
from ucmar.modules.messenger import (
    AttentionMessenger,
    IC3NetAggregator,
    TarMACMessenger,
    ZeroMessenger,
    masked_softmax,
)
from ucmar.modules.neighbours import NeighbourSelector, gather_agents, pairwise_distance
from ucmar.modules.policy import Policy
from ucmar.modules.recurrent import RecurrentCore

__all__ = [
    "ActorParts",
    "AttentionMessenger",
    "ConstantGate",
    "IC3NetAggregator",
    "IC3NetGate",
    "MessageFusion",
    "NeighbourSelector",
    "ObservationEncoder",
    "Policy",
    "PolicyHead",
    "RandomGate",
    "RecurrentCore",
    "ResidualQuantileCritic",
    "StudentGate",
    "TarMACMessenger",
    "ZeroMessenger",
    "build_actor",
    "execution_mode",
    "gather_agents",
    "hard_gates",
    "masked_softmax",
    "pairwise_distance",
    "quantile_mad",
    "quantile_range",
    "sampling_temperature",
]
