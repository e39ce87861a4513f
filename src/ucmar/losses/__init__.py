"""ucmar's losses: :class:`UcmarLoss` (Eq. 36, a TorchRL ``ClipPPOLoss``), its value estimator,
the gate teacher (Eq. 24-31, 38), the quantile critic loss (Eq. 37) and
:class:`CloningLoss`, behaviour cloning of an expert, and :class:`KickstartLoss`, the KL to a
frozen reference policy during PPO (TorchRL ``LossModule`` s)."""

from ucmar.losses.cloning import CloningLoss
from ucmar.losses.kickstart import KickstartLoss
from ucmar.losses.objective import UcmarLoss
from ucmar.losses.quantile import (
    quantile_critic_loss,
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
    gate_targets,
    message_kl,
    policy_gain,
    top2_entropy,
)
from ucmar.losses.value import OnePassGAE

__all__ = [
    "TARGETS",
    "CloningLoss",
    "KickstartLoss",
    "OnePassGAE",
    "TeacherGateLoss",
    "UcmarLoss",
    "communication_cost",
    "entropy_reduction",
    "gate_loss",
    "gate_targets",
    "message_kl",
    "policy_gain",
    "quantile_critic_loss",
    "quantile_huber_elementwise",
    "quantile_huber_loss",
    "quantile_midpoints",
    "top2_entropy",
]
