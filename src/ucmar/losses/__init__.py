"""ucmar's loss: :class:`UcmarLoss` (Eq. 36, a TorchRL ``ClipPPOLoss``), its value estimator,
the gate teacher (Eq. 24-31, 38) and the quantile critic loss (Eq. 37)."""

from ucmar.losses.objective import UcmarLoss
from ucmar.losses.quantile import (
    quantile_huber_elementwise,
    quantile_huber_loss,
    quantile_midpoints,
)
from ucmar.losses.teacher import (
    TARGETS,
    TeacherGateLoss,
    communication_cost,
    entropy_reduction,
    gate_loss,
    gate_precision_recall,
    gate_targets,
    message_kl,
    message_statistics,
    policy_gain,
    top2_entropy,
)
from ucmar.losses.value import OnePassGAE

__all__ = [
    "OnePassGAE",
    "TARGETS",
    "TeacherGateLoss",
    "UcmarLoss",
    "communication_cost",
    "entropy_reduction",
    "gate_loss",
    "gate_precision_recall",
    "gate_targets",
    "message_kl",
    "message_statistics",
    "policy_gain",
    "quantile_huber_elementwise",
    "quantile_huber_loss",
    "quantile_midpoints",
    "top2_entropy",
]
