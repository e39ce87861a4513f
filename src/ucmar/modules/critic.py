"""Residual distributional critic (paper Eq. 32-35) and quantile spread measures (Eq. 7-8)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from ucmar import keys
from ucmar.config import ModelConfig
from ucmar.masking import active_mask
from ucmar.modules.return_norm import ReturnNormalizer
from ucmar.modules.shared_mlp import SharedAgentMLP


def quantile_range(quantiles: torch.Tensor) -> torch.Tensor:
    """Range ``z_K - z_1`` of the quantiles on the last dim (Eq. 7), keepdim.

    Computed as ``max - min``, which is ``z_K - z_1`` of the *sorted* quantiles: nothing forces
    a quantile head's outputs to be ordered, so the raw last-minus-first could be negative.
    """
    return quantiles.amax(-1, keepdim=True) - quantiles.amin(-1, keepdim=True)


def quantile_mad(quantiles: torch.Tensor) -> torch.Tensor:
    """Mean absolute deviation ``1/K sum_k |z_k - mean(z)|`` on the last dim (Eq. 8), keepdim."""
    mean = quantiles.mean(-1, keepdim=True)
    return (quantiles - mean).abs().mean(-1, keepdim=True)


class ResidualQuantileCritic(TensorDictModuleBase):
    """``Q_wc = V_nc(z_obs) + V_delta(z_obs, z_fuse - z_obs)``, K quantiles per agent.

    - Base head (Eq. 32): ``Q_nc = V_nc(z_obs)``, an MLP (TorchRL's ``MultiAgentMLP``,
      ``share_params=True``, through :class:`~ucmar.modules.shared_mlp.SharedAgentMLP`;
      the residual head below is a gated product, not an MLP, and stays hand-written). With ``centralised=True`` it also
      sees the mean ``z_obs`` of the environment's active agents (permutation invariant, the
      CTDE option; training only, the critic is never used at execution).
    - Residual head (Eq. 33-34): ``z_delta = z_fuse - z_obs``,
      ``dQ = W_2 ELU(W_1 (tanh(W_d z_delta) * ELU(W_z z_obs + b)))`` with ``W_d``, ``W_1``,
      ``W_2`` bias-free, so ``dQ = 0`` exactly when ``z_delta = 0``: with a closed gate (or the
      ``none`` strategy) ``Q_wc = Q_nc`` and the base head alone is the no-communication
      value, as Eq. 32 defines it.
    - Eq. 35: ``Q_wc = Q_nc + dQ``, ``V_wc = mean_k Q_wc`` (written to ``state_value`` for
      GAE), and the spread ``max_k - min_k`` of ``Q_wc`` (Eq. 7 on sorted quantiles).

    Quantiles are not forced to be sorted; the quantile Huber loss orders them in practice.

    With ``value_norm=True`` (value normalisation, beyond the paper: MAPPO's ValueNorm) the
    heads predict standardised returns and the outputs are mapped back to return units with
    the running statistics of :attr:`return_norm` (:class:`ReturnNormalizer`):
    ``Q_nc = mean + std * V_nc``, ``dQ = std * V_delta``, so ``dQ = 0`` still holds exactly
    at ``z_delta = 0`` and everything downstream (GAE, the spread) reads return units. The
    loss compares :meth:`normalise_returns` of both sides; :meth:`observe_returns` updates
    the statistics (once per rollout, in the training loop).

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``z_fuse`` ``(*B, N, d)``, ``active`` bool ``(*B, N)``
        (only read with ``centralised``; optional).
        out: ``quantiles_nc``, ``quantiles_delta``, ``quantiles`` ``(*B, N, K)``;
        ``state_value``, ``value_uncertainty`` ``(*B, N, 1)``.

    Args:
        d: size of ``z_obs`` / ``z_fuse``.
        n_quantiles: ``K``.
        hidden: hidden width of both heads (default ``2 d`` of the default ``d``, as
            :func:`ucmar.strategies.build_from_config` builds it).
        centralised: base head also sees the mean of the active agents' ``z_obs``.
        detach_input: stop critic gradients from reaching the actor's representation.
        value_norm: predict standardised returns (see above).
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        n_quantiles: int = ModelConfig.quantiles,
        hidden: int = 2 * ModelConfig.hidden,
        centralised: bool = ModelConfig.centralised_critic,
        detach_input: bool = False,
        value_norm: bool = ModelConfig.value_norm,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.Z_FUSE, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = (
            keys.QUANTILES_NC,
            keys.QUANTILES_DELTA,
            keys.QUANTILES,
            keys.STATE_VALUE,
            keys.VALUE_UNCERTAINTY,
        ),
    ) -> None:
        super().__init__()
        if n_quantiles < 1:
            raise ValueError(f"n_quantiles must be >= 1, got n_quantiles={n_quantiles!r}")
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.n_quantiles = n_quantiles
        self.centralised = centralised
        self.detach_input = detach_input
        self.base = SharedAgentMLP(2 * d if centralised else d, n_quantiles, depth=2,
                                   num_cells=hidden)
        self.context = nn.Sequential(nn.Linear(d, hidden), nn.ELU())
        self.w_delta = nn.Linear(d, hidden, bias=False)
        self.residual = nn.Sequential(
            nn.Linear(hidden, hidden, bias=False),
            nn.ELU(),
            nn.Linear(hidden, n_quantiles, bias=False),
        )
        self.return_norm = ReturnNormalizer() if value_norm else None

    def normalise_returns(self, returns: torch.Tensor) -> torch.Tensor:
        """Return-unit values (targets or this critic's outputs) in the units the heads
        learn: standardised with ``return_norm``, unchanged without it."""
        return returns if self.return_norm is None else self.return_norm.normalise(returns)

    def observe_returns(self, targets: torch.Tensor, active: torch.Tensor | None = None) -> None:
        """Update the return statistics with a rollout's value targets ``(*B, N, 1)``, those
        of the ``active`` ``(*B, N)`` agents when given; a no-op (no work at all) without
        value normalisation."""
        if self.return_norm is not None:
            self.return_norm.update(targets if active is None else targets[active])

    def base_quantiles(
        self, z_obs: torch.Tensor, active: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``Q_nc`` ``(*B, N, K)`` (Eq. 32)."""
        if self.centralised:
            if active is None:
                active = torch.ones(z_obs.shape[:-1], dtype=torch.bool, device=z_obs.device)
            weight = active.unsqueeze(-1).to(z_obs.dtype)
            count = weight.sum(-2, keepdim=True).clamp_min(1)
            team = ((weight * z_obs).sum(-2, keepdim=True) / count).expand_as(z_obs)
            z_obs = torch.cat([z_obs, team], dim=-1)
        return self.base(z_obs)

    def residual_quantiles(self, z_obs: torch.Tensor, z_delta: torch.Tensor) -> torch.Tensor:
        """``dQ`` ``(*B, N, K)`` (Eq. 34); exactly 0 where ``z_delta`` is 0."""
        return self.residual(torch.tanh(self.w_delta(z_delta)) * self.context(z_obs))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z_obs = tensordict.get(self.in_keys[0])
        z_fuse = tensordict.get(self.in_keys[1])
        if self.detach_input:
            z_obs, z_fuse = z_obs.detach(), z_fuse.detach()
        active = (
            active_mask(tensordict, self.in_keys[2], z_obs.shape[:-1]) if self.centralised else None
        )
        q_nc = self.base_quantiles(z_obs, active)
        dq = self.residual_quantiles(z_obs, z_fuse - z_obs)
        if self.return_norm is not None:
            q_nc, dq = self.return_norm.denormalise(q_nc), self.return_norm.std * dq
        q_wc = q_nc + dq
        for key, value in zip(
            self.out_keys,
            (q_nc, dq, q_wc, q_wc.mean(-1, keepdim=True), quantile_range(q_wc)),
        ):
            tensordict.set(key, value)
        return tensordict
