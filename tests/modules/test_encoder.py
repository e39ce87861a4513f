"""The CNN encoder's compute path: channels-last layout, bf16 autocast, torch.compile switch."""

from __future__ import annotations

import io

import pytest
import torch
import torch.nn.functional as F

from ucmar.config import AlgoConfig, ConfigError, ExperimentConfig, validate
from ucmar.modules import ObservationEncoder


def observations(batch=6, n=4, size=11, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return (torch.rand(batch, n, 3, size, size, generator=gen) > 0.7).float()


def reference_cnn(encoder, obs):
    """The paper's CNN written out with functional ops on contiguous NCHW tensors."""
    conv1, conv2, linear = encoder.net[0], encoder.net[2], encoder.net[5]
    x = obs.reshape(-1, *obs.shape[-3:]).contiguous()
    h = F.elu(F.conv2d(x, conv1.weight.contiguous(), conv1.bias, padding=1))
    h = F.elu(F.conv2d(h, conv2.weight.contiguous(), conv2.bias, stride=2, padding=1))
    z = F.elu(F.linear(h.reshape(h.shape[0], -1), linear.weight, linear.bias))
    return z.reshape(*obs.shape[:-3], -1)


def test_channels_last_layout_computes_the_plain_nchw_cnn():
    torch.manual_seed(0)
    enc = ObservationEncoder(d=16, channels=8)
    obs = observations()
    z = enc.encode(obs)
    assert z.shape == (6, 4, 16) and z.dtype == torch.float32
    torch.testing.assert_close(z, reference_cnn(enc, obs), rtol=1e-5, atol=1e-6)


def test_inplace_elus_give_the_same_gradients_as_the_reference():
    torch.manual_seed(0)
    enc = ObservationEncoder(d=16, channels=8)
    obs = observations()
    enc.encode(obs).square().sum().backward()
    ours = [p.grad.clone() for p in enc.parameters()]
    enc.zero_grad()
    reference_cnn(enc, obs).square().sum().backward()
    for got, want in zip(ours, (p.grad for p in enc.parameters())):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)


def test_bf16_runs_in_bf16_and_returns_float32_close_to_fp32():
    torch.manual_seed(0)
    enc = ObservationEncoder(d=16, channels=8)
    obs = observations()
    fp32 = enc.encode(obs)
    enc.set_compute("bf16")
    bf16 = enc.encode(obs)
    assert bf16.dtype == torch.float32
    assert not torch.equal(bf16, fp32)  # the autocast did change the arithmetic
    # bf16 keeps 8 significant bits: a relative error of a few 2^-8 through three layers
    torch.testing.assert_close(bf16, fp32, rtol=0.05, atol=0.02)
    enc.set_compute("fp32")
    torch.testing.assert_close(enc.encode(obs), fp32, rtol=0, atol=0)


def test_bad_precision_is_rejected_with_the_choices():
    with pytest.raises(ValueError, match=r"precision='fp16'.*\('fp32', 'bf16'\)"):
        ObservationEncoder().set_compute("fp16")
    cfg = ExperimentConfig(algo=AlgoConfig(precision="fp16"))
    with pytest.raises(ConfigError, match="algo.precision='fp16'"):
        validate(cfg)


def test_failed_compilation_warns_once_and_runs_eagerly(monkeypatch):
    calls = []

    def broken(*args):
        calls.append(1)
        raise RuntimeError("backend exploded\nsecond line")

    monkeypatch.setattr(torch, "compile", lambda module, dynamic: broken)
    torch.manual_seed(0)
    enc = ObservationEncoder(d=16, channels=8)
    obs = observations()
    enc.set_compute(compile=True)
    with pytest.warns(RuntimeWarning, match=r"\(RuntimeError: backend exploded\); running it eagerly"):
        z = enc.encode(obs)
    torch.testing.assert_close(z, reference_cnn(enc, obs), rtol=1e-5, atol=1e-6)
    enc.encode(obs)  # the eager net from now on: the broken compiler is not retried
    assert calls == [1]


def test_compiled_encoder_pickles_as_the_eager_one_and_keeps_its_state_dict(monkeypatch):
    monkeypatch.setattr(torch, "compile", lambda module, dynamic: module)
    torch.manual_seed(0)
    enc = ObservationEncoder(d=16, channels=8)
    keys_before = list(enc.state_dict())
    enc.set_compute("bf16", compile=True)
    assert list(enc.state_dict()) == keys_before
    buffer = io.BytesIO()
    torch.save(enc, buffer)
    buffer.seek(0)
    loaded = torch.load(buffer, weights_only=False)
    assert loaded.__dict__["_compiled"] is None and loaded.precision == "bf16"
    obs = observations()
    torch.testing.assert_close(loaded.encode(obs), enc.encode(obs), rtol=0, atol=0)
