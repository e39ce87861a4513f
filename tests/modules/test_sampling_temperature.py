"""The sampling temperature of the policy head (eval.temperature)."""

import math

import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.config import ConfigError, validate
from ucmar.modules import PolicyHead, sampling_temperature


def _logits(head):
    td = TensorDict({keys.Z_FUSE: torch.zeros(1, 3, 4)}, batch_size=[])
    return head(td).get(keys.LOGITS)


def test_temperature_divides_the_logits_and_comes_back():
    head = PolicyHead(d=4, n_actions=5, hidden=8)
    raw = _logits(head)
    with sampling_temperature(head, 2.0):
        scaled = _logits(head)
        # what the teacher reads is never scaled
        z = torch.randn(1, 3, 4)
        assert torch.equal(head.logits(z), head.net(z))
    assert torch.allclose(scaled, raw / 2.0, rtol=0, atol=0)
    assert torch.equal(_logits(head), raw)  # restored on exit
    assert head.temperature == 1.0


def test_probabilities_at_a_temperature_by_hand():
    # logits (0, ln 4): softmax = (1/5, 4/5); at T = 2, (0, ln 2): (1/3, 2/3)
    logits = torch.tensor([0.0, math.log(4.0)])
    head = PolicyHead(d=2, n_actions=2, hidden=4)
    head.logits = lambda z: logits.expand(*z.shape[:-1], 2)  # a head with fixed logits
    td = TensorDict({keys.Z_FUSE: torch.zeros(1, 1, 2)}, batch_size=[])
    with sampling_temperature(head, 2.0):
        probs = torch.softmax(head(td).get(keys.LOGITS), -1).reshape(-1)
    assert probs.tolist() == pytest.approx([1 / 3, 2 / 3], abs=1e-7)


def test_a_temperature_must_be_positive(tiny):
    head = PolicyHead(d=4, n_actions=5, hidden=8)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="temperature"), sampling_temperature(head, bad):
            pass
    cfg = tiny()
    cfg.eval.temperature = 0.0
    with pytest.raises(ConfigError, match="eval.temperature=0.0"):
        validate(cfg)
