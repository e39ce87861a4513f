"""The mean of the fitted quantile heads is the value GAE reads (V_wc = mean_k Q_wc): with
the training default kappa it must recover E[G]; with kappa = 1 (QR-DQN's) it does not."""

import pytest
import torch

from ucmar.config import AlgoConfig
from ucmar.losses import quantile_huber_loss

K = 16  # the default model.quantiles


def fit_quantiles(samples: torch.Tensor, kappa: float, steps: int = 300, lr: float = 8.0):
    """Plain full-batch gradient descent from 0 on K free quantiles, step size decaying
    linearly to 0 (so that it settles on the loss's kinks instead of hopping over them)."""
    q = torch.zeros(K, requires_grad=True)
    for step in range(steps):
        loss = quantile_huber_loss(q.expand(len(samples), K), samples, kappa=kappa)
        (grad,) = torch.autograd.grad(loss, q)
        with torch.no_grad():
            q -= lr * (1.0 - step / steps) * grad
    return q.detach()


def three_atom_returns() -> torch.Tensor:
    # G = 0 w.p. 0.1, 0.5 w.p. 0.3, 1 w.p. 0.6, as 100 samples in exact proportion
    return torch.tensor([0.0] * 10 + [0.5] * 30 + [1.0] * 60)


def test_the_default_kappa_recovers_the_mean_return():
    # E[G] = 0.1 * 0 + 0.3 * 0.5 + 0.6 * 1 = 0.75 by hand
    q = fit_quantiles(three_atom_returns(), AlgoConfig().kappa)
    assert q.mean().item() == pytest.approx(0.75, rel=0.02)


def test_kappa_one_learns_expectiles_and_misses_the_mean():
    # kappa = 1 with returns in [0, 1]: every residual is in the quadratic part, the heads
    # are expectiles, and their mean is 0.7125, 5% low (documented in losses/quantile.py)
    q = fit_quantiles(three_atom_returns(), 1.0)
    assert abs(q.mean().item() - 0.75) > 0.02 * 0.75
    # the tau_1 = 1/32 expectile e solves tau * E[(G - e)+] = (1 - tau) * E[(e - G)+]; it
    # lies strictly between the atoms 0 and 0.5, where a quantile head could not be
    assert 0.05 < q.min().item() < 0.45


def test_bernoulli_return_old_and_new_kappa():
    # the case, G ~ Bernoulli(0.9), E[G] = 0.9. Quantile heads: the midpoints
    # tau_1 = 1/32 and tau_2 = 3/32 lie below P(G = 0) = 0.1, the other 14 above, so the
    # mean of exact quantiles is 14/16 = 0.875 (the midpoint rule's O(1/K) error, 2.8% low).
    # Expectile heads (kappa = 1): e_k = 0.9 tau_k / (0.9 tau_k + 0.1 (1 - tau_k)), whose
    # mean over the 16 midpoints is 0.8174 (9% low).
    samples = torch.tensor([0.0] * 10 + [1.0] * 90)
    taus = (2 * torch.arange(1, K + 1, dtype=torch.float64) - 1) / (2 * K)
    expectile_mean = (0.9 * taus / (0.9 * taus + 0.1 * (1 - taus))).mean().item()
    assert fit_quantiles(samples, 1.0).mean().item() == pytest.approx(expectile_mean, abs=2e-3)
    assert fit_quantiles(samples, AlgoConfig().kappa).mean().item() == pytest.approx(0.875,
                                                                                     abs=5e-3)
