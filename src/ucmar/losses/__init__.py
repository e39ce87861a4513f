"""ucmar's loss terms: the gate teacher (Eq. 24-31, 38) and the quantile critic loss (Eq. 37)."""

from ucmar.losses.quantile import quantile_huber_loss, quantile_midpoints
from ucmar.losses.teacher import (
    TARGETS,
    TeacherGateLoss,
    communication_cost,
    entropy_reduction,
    gate_loss,
    gate_targets,
    top2_entropy,
)

__all__ = [
    "TARGETS",
    "TeacherGateLoss",
    "communication_cost",
    "entropy_reduction",
    "gate_loss",
    "gate_targets",
    "quantile_huber_loss",
    "quantile_midpoints",
    "top2_entropy",
]
