"""Quantile Huber loss of QR-DQN (Dabney et al., 2018), the critic loss of paper Eq. 37.

Why the training default is a small ``kappa`` (``algo.kappa``, 0.05): the minimiser of
``rho_tau`` is the ``tau``-quantile only where ``|u| > kappa``, the linear part. Inside
``|u| <= kappa`` the loss is the asymmetric square ``|tau - 1[u<0]| u^2 / 2``, whose
minimiser is the ``tau``-*expectile*. With QR-DQN's ``kappa = 1`` and returns of order 1
(a goal reward of 1, discounted) nearly every residual lies in the quadratic part, so the
heads learn expectiles, and their mean ``V_wc = mean_k Q_wc``, which GAE reads, is biased
towards the median: fitted to a Bernoulli(0.9) return with K = 16 it is 0.817 instead of
0.9 (``tests/losses/test_quantile_mean.py``). With ``kappa`` well below the gaps between
the return's atoms the heads are quantiles and their mean is the midpoint rule for
``E[G] = int_0^1 F^-1(tau) dtau``: exact up to ``O(1/K)`` (0.875 for that Bernoulli,
``14/16``: two of the sixteen midpoints lie below ``P(G = 0) = 0.1``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from ucmar import keys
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
    loss's slope for large ``|u|`` at ``|tau - 1[u<0]|`` whatever ``kappa``; with
    ``kappa = 1`` (QR-DQN's value, this function's default) the division changes nothing.
    Training passes ``algo.kappa`` (see the module docstring for why it is small). ``kappa = 0`` is the plain quantile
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


def quantile_critic_loss(
    critic: Callable[[TensorDictBase], TensorDictBase],
    tensordict: TensorDictBase,
    *,
    kappa: float,
    quantiles_key: NestedKey = keys.QUANTILES,
    target_key: NestedKey = keys.VALUE_TARGET,
) -> torch.Tensor:
    """The critic term of Eq. 37 per agent-step, ``(*B, N)``: the one implementation that
    PPO's :meth:`UcmarLoss.loss_critic <ucmar.losses.UcmarLoss.loss_critic>` and behaviour
    cloning's :class:`~ucmar.losses.CloningLoss` share.

    Runs ``critic`` on ``tensordict`` (it reads what the actor wrote there, ``z_obs`` /
    ``z_fuse``, Eq. 33) and returns :func:`quantile_huber_elementwise` of its quantiles
    against the targets (lambda-returns in PPO, the demonstrations' discounted returns in
    cloning), unweighted and unreduced. With value normalisation (``model.value_norm``)
    both sides are in the critic's standardised units (``kappa`` then in units of the
    return's standard deviation); a critic without ``normalise_returns`` compares return
    units.
    """
    critic(tensordict)
    normalise = getattr(critic, "normalise_returns", lambda x: x)
    return quantile_huber_elementwise(normalise(tensordict.get(quantiles_key)),
                                      normalise(tensordict.get(target_key)), kappa=kappa)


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
