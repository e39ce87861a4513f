"""Never a bad checkpoint: a non-finite gradient, loss or state stops training before the
weights or the checkpoint are touched, with a message naming what really exists."""

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from cli_helpers import TINY

from ucmar import run
from ucmar.errors import DivergedError
from ucmar.losses.objective import UcmarLoss
from ucmar.training import loop
from ucmar.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def nan_gradients_at_call(monkeypatch, call: int):
    """From the ``call``-th gradient clipping on (2 per iteration in the tiny config), the
    gradients are NaN while the loss stays finite; returns the parameters it saw."""
    real = torch.nn.utils.clip_grad_norm_
    state = {"calls": 0, "params": None}

    def clip(parameters, max_norm, *args, **kwargs):
        parameters = list(parameters)
        state["calls"] += 1
        state["params"] = parameters
        if state["calls"] >= call:
            for p in parameters:
                if p.grad is not None:
                    p.grad.fill_(math.nan)
        return real(parameters, max_norm, *args, **kwargs)

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", clip)
    return state


def test_a_nan_gradient_stops_before_the_weights_and_keeps_the_good_checkpoint(tiny, monkeypatch):
    cfg = tiny()  # 4 iterations of 2 updates, a checkpoint after iterations 1 and 3
    state = nan_gradients_at_call(monkeypatch, 5)  # the first update of iteration 2
    with pytest.raises(loop.NonFiniteLossError) as info:
        loop.train(cfg)
    checkpoint = Path(cfg.run_dir) / "checkpoint.pt"
    message = str(info.value)
    assert "diverged at iteration 2: non-finite gradient" in message
    assert f"after 2 iteration(s), is kept at '{checkpoint}'" in message
    saved = load_checkpoint(checkpoint)  # finite, else load_checkpoint would refuse it
    assert saved["iteration"] == 2
    # the weights were not stepped with the NaN gradient: still finite in memory
    assert all(torch.isfinite(p).all() for p in state["params"])
    assert json.loads((Path(cfg.run_dir) / "diverged.json").read_text())["iteration"] == 2


def test_a_resumed_run_that_diverges_at_the_same_iteration_says_so(tiny, monkeypatch):
    cfg = tiny()
    nan_gradients_at_call(monkeypatch, 5)
    with pytest.raises(loop.NonFiniteLossError) as first:
        loop.train(cfg)
    assert "before too" not in str(first.value)
    nan_gradients_at_call(monkeypatch, 1)  # the resumed run starts at iteration 2
    with pytest.raises(loop.NonFiniteLossError) as again:
        loop.train(replace(cfg, resume=True))
    assert "diverged at iteration 2" in str(again.value)
    assert "the run diverged at iteration 2 before too" in str(again.value)


def test_a_nan_loss_before_any_checkpoint_says_that_none_exists(tiny, monkeypatch):
    cfg = tiny()
    monkeypatch.setattr(UcmarLoss, "total", staticmethod(lambda losses: torch.tensor(math.nan)))
    with pytest.raises(loop.NonFiniteLossError) as info:
        loop.train(cfg)
    assert "diverged at iteration 0: non-finite loss nan" in str(info.value)
    assert "no checkpoint exists" in str(info.value)
    assert not (Path(cfg.run_dir) / "checkpoint.pt").exists()


def test_a_non_finite_state_is_neither_saved_nor_loaded(tmp_path):
    path = tmp_path / "checkpoint.pt"
    good = {"w": torch.ones(3)}
    save_checkpoint(path, policy=good, optimiser={"state": {}}, iteration=1)
    before = path.read_bytes()
    with pytest.raises(DivergedError, match=r"policy\.w"):
        save_checkpoint(path, policy={"w": torch.tensor([1.0, math.inf])},
                        optimiser={"state": {}}, iteration=2)
    with pytest.raises(DivergedError, match=r"optimiser\.state\.0\.exp_avg"):
        save_checkpoint(path, policy=good, iteration=2,
                        optimiser={"state": {0: {"exp_avg": torch.tensor([math.nan])}}})
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == [path.name]
    bad = tmp_path / "bad.pt"
    torch.save({"format_version": 1, "policy": {"w": torch.tensor([math.nan])}}, bad)
    with pytest.raises(CheckpointError, match="holds non-finite values"):
        load_checkpoint(bad)


def test_the_cli_ends_a_divergence_in_one_line_and_exit_3(invoke, tmp_path, monkeypatch):
    nan_gradients_at_call(monkeypatch, 1)
    result = invoke(run.command, [*TINY, f"hydra.run.dir={tmp_path / 'run'}"], tmp_path)
    assert result.code == 3
    assert len(result.lines) == 1 and "Traceback" not in result.err
    assert result.err.startswith("error: training diverged at iteration 0")
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
