"""Running statistics of the critic's return targets: value normalisation (MAPPO's ValueNorm).

Beyond the paper: Yu et al. (2022, "The surprising effectiveness of PPO in cooperative
multi-agent games") train the critic on standardised returns. :class:`ReturnNormalizer`
keeps exponentially weighted, debiased estimates of the mean and the second moment of the
value targets, and the critic predicts ``(G - mean) / std`` (see
:class:`~ucmar.modules.critic.ResidualQuantileCritic`).
"""

from __future__ import annotations

import torch
from torch import nn


class ReturnNormalizer(nn.Module):
    """``mean`` and ``std`` of the return targets seen so far, updated once per rollout.

    After ``t`` updates with batch means ``x_1 .. x_t`` (and second moments ``s_i``),
    ``mean = sum_i w_i x_i`` with ``w_i = (1 - beta) beta^(t - i) / (1 - beta^t)`` (the
    debiased exponential average; the first update gives the batch's own mean), likewise the
    second moment, and ``std = sqrt(max(second - mean^2, var_floor))``. Before any update
    ``mean = 0`` and ``std = 1``: normalising is the identity.

    The statistics are buffers, so they are saved with the policy's state dict and a resumed
    run continues from them.

    Args:
        beta: weight of the past per update (one update per rollout).
        var_floor: the smallest variance used, so that near-constant returns are not blown up.
    """

    def __init__(self, beta: float = 0.99, var_floor: float = 1e-2) -> None:
        super().__init__()
        if not 0 <= beta < 1:
            raise ValueError(f"beta must lie in [0, 1), got beta={beta!r}")
        if not var_floor > 0:
            raise ValueError(f"var_floor must be > 0, got var_floor={var_floor!r}")
        self.beta = beta
        self.var_floor = var_floor
        self.register_buffer("running_mean", torch.zeros(()))
        self.register_buffer("running_mean_sq", torch.zeros(()))
        self.register_buffer("debias", torch.zeros(()))

    @torch.no_grad()
    def update(self, targets: torch.Tensor) -> None:
        """Fold in a batch of return targets (any shape, all used)."""
        targets = targets.detach().to(self.running_mean.dtype)
        if targets.numel() == 0:
            return
        beta = self.beta
        self.running_mean.mul_(beta).add_((1 - beta) * targets.mean())
        self.running_mean_sq.mul_(beta).add_((1 - beta) * targets.pow(2).mean())
        self.debias.mul_(beta).add_(1 - beta)

    @property
    def mean(self) -> torch.Tensor:
        # 0 before any update (running_mean is 0 then, and the divisor is kept above 0)
        return self.running_mean / self.debias.clamp_min(torch.finfo(self.debias.dtype).tiny)

    @property
    def std(self) -> torch.Tensor:
        second = self.running_mean_sq / self.debias.clamp_min(torch.finfo(self.debias.dtype).tiny)
        std = (second - self.mean.pow(2)).clamp_min(self.var_floor).sqrt()
        return torch.where(self.debias > 0, std, torch.ones_like(std))

    def normalise(self, returns: torch.Tensor) -> torch.Tensor:
        """``(G - mean) / std``."""
        return (returns - self.mean) / self.std

    def denormalise(self, values: torch.Tensor) -> torch.Tensor:
        """``mean + std * v``: a normalised prediction back in return units."""
        return self.mean + self.std * values
