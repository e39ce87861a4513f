import pytest
import torch

from ucmar.losses import quantile_huber_loss, quantile_midpoints


def test_midpoints():
    assert quantile_midpoints(4).tolist() == [0.125, 0.375, 0.625, 0.875]


def test_hand_case_inside_huber_region():
    # K = 2, tau = (0.25, 0.75); u = 1 - (0, 2) = (1, -1); Huber 0.5 each;
    # weights |0.25 - 0| = 0.25 and |0.75 - 1| = 0.25 -> mean(0.125, 0.125)
    loss = quantile_huber_loss(torch.tensor([0.0, 2.0]), torch.tensor(1.0))
    assert loss.item() == pytest.approx(0.125)


def test_hand_case_linear_region_and_kappa_division():
    q = torch.tensor([[0.0, 0.0]])
    target = torch.tensor([3.0])
    # kappa 1: Huber(3) = 3 - 0.5 = 2.5; weights 0.25, 0.75 -> (0.625 + 1.875) / 2
    assert quantile_huber_loss(q, target).item() == pytest.approx(1.25)
    # kappa 2: Huber(3) = 2 (3 - 1) = 4, divided by kappa -> 2; (0.5 + 1.5) / 2
    assert quantile_huber_loss(q, target, kappa=2.0).item() == pytest.approx(1.0)
    # kappa 0: pinball, |u| = 3 -> (0.75 + 2.25) / 2
    assert quantile_huber_loss(q, target, kappa=0.0).item() == pytest.approx(1.5)


def test_target_shapes_and_mask():
    q = torch.tensor([[0.0, 2.0], [0.0, 0.0]])
    target = torch.tensor([1.0, 3.0])
    both = quantile_huber_loss(q, target)
    assert both.item() == pytest.approx((0.125 + 1.25) / 2)
    assert quantile_huber_loss(q, target.unsqueeze(-1)).item() == pytest.approx(both.item())
    masked = quantile_huber_loss(q, target, mask=torch.tensor([True, False]))
    assert masked.item() == pytest.approx(0.125)
    assert quantile_huber_loss(
        q, target, mask=torch.tensor([[False], [True]])
    ).item() == pytest.approx(1.25)
    assert quantile_huber_loss(q, target, mask=torch.tensor([False, False])).item() == 0.0
    with pytest.raises(ValueError, match="target shape"):
        quantile_huber_loss(q, torch.zeros(3))
    with pytest.raises(ValueError, match="kappa"):
        quantile_huber_loss(q, target, kappa=-1.0)


def test_gradient_descent_finds_the_quantiles():
    # targets 0..99 uniformly: the tau_k-quantiles of K = 4 are near 12.5, 37.5, 62.5, 87.5
    targets = torch.arange(100.0)
    q = torch.zeros(4, requires_grad=True)
    opt = torch.optim.SGD([q], lr=20.0)
    for _ in range(400):
        opt.zero_grad()
        quantile_huber_loss(q.expand(100, 4), targets).backward()
        opt.step()
    assert torch.allclose(q.detach(), torch.tensor([12.5, 37.5, 62.5, 87.5]), atol=1.5)
