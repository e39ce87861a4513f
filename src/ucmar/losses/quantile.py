"""Quantile Huber loss of QR-DQN (Dabney et al., 2018), the critic loss of paper Eq. 37."""

from __future__ import annotations

import torch

from ucmar.masking import masked_mean


def quantile_midpoints(n_quantiles: int, *, dtype=None, device=None) -> torch.Tensor:
    """``tau_k = (2k - 1) / (2K)`` for ``k = 1..K``, shape ``(K,)``."""
    k = torch.arange(1, n_quantiles + 1, dtype=dtype or torch.float32, device=device)
    return (2 * k - 1) / (2 * n_quantiles)


def quantile_huber_loss(
    quantiles: torch.Tensor,
    target: torch.Tensor,
    kappa: float = 1.0,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Mean over elements of ``rho_tau_k(u) = |tau_k - 1[u < 0]| * L_kappa(u) / kappa``.

    ``u = target - quantile_k``, ``tau_k = (2k - 1) / (2K)``, and the Huber loss
    ``L_kappa(u) = u^2 / 2`` if ``|u| <= kappa`` else ``kappa (|u| - kappa / 2)``.
    As in QR-DQN (their Eq. 10) the Huber term is divided by ``kappa``, which keeps the
    loss's slope for large ``|u|`` at ``|tau - 1[u<0]|`` whatever ``kappa``; with the default
    ``kappa = 1`` the division changes nothing. ``kappa = 0`` is the plain quantile
    (pinball) loss ``|tau_k - 1[u < 0]| * |u|``. The target is treated as a constant
    (callers pass detached lambda-returns).

    Args:
        quantiles: ``(..., K)`` predicted quantiles (any order, ``k`` is the position).
        target: ``(...)`` or ``(..., 1)`` scalar targets (e.g. lambda-returns).
        kappa: Huber threshold, >= 0.
        mask: optional bool ``(...)`` or ``(..., 1)``; the mean runs over the True elements
            (times K). An all-False mask gives 0.

    Returns:
        A scalar tensor: ``(1 / (M K)) sum_{elements, k} rho_tau_k(u)`` (Eq. 37 averaged
        over the ``M`` selected elements).
    """
    lead = quantiles.shape[:-1]
    loss = _quantile_huber(quantiles, target, kappa)
    if mask is None:
        return loss.mean()
    mask = mask.to(torch.bool)
    if mask.shape == lead:
        mask = mask.unsqueeze(-1)
    return masked_mean(loss, mask)


def quantile_huber_elementwise(
    quantiles: torch.Tensor, target: torch.Tensor, kappa: float = 1.0
) -> torch.Tensor:
    """``(1 / K) sum_k rho_tau_k(u)`` per element, shape ``quantiles.shape[:-1]``: the
    per-agent-step terms whose (masked) mean is :func:`quantile_huber_loss`."""
    return _quantile_huber(quantiles, target, kappa).mean(-1)


def _quantile_huber(quantiles: torch.Tensor, target: torch.Tensor, kappa: float) -> torch.Tensor:
    """``rho_tau_k(u)`` ``(..., K)``; validates ``kappa`` and the target's shape."""
    if kappa < 0:
        raise ValueError(f"kappa must be >= 0, got kappa={kappa!r}")
    lead = quantiles.shape[:-1]
    if target.shape == lead:
        target = target.unsqueeze(-1)
    elif target.shape != (*lead, 1):
        raise ValueError(
            f"target shape {tuple(target.shape)} does not match quantiles {tuple(quantiles.shape)}: "
            f"expected {tuple(lead)} or {(*lead, 1)}"
        )
    tau = quantile_midpoints(quantiles.shape[-1], dtype=quantiles.dtype, device=quantiles.device)
    u = target - quantiles  # (..., K)
    abs_u = u.abs()
    if kappa == 0:
        spread = abs_u
    else:
        huber = torch.where(abs_u <= kappa, 0.5 * u.pow(2), kappa * (abs_u - 0.5 * kappa))
        spread = huber / kappa
    return (tau - (u.detach() < 0).to(u.dtype)).abs() * spread
