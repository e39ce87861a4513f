"""The learning-rate and entropy-weight schedules (algo.lr_schedule, algo.entropy_schedule)."""

import csv
from dataclasses import replace

import pytest

from ucmar.config import ConfigError, validate
from ucmar.training.loop import train
from ucmar.training.schedules import schedule_factor


def test_schedule_factors_by_hand():
    # 4 iterations: linear gives 1, 3/4, 1/2, 1/4 at the start of iterations 0..3
    assert [schedule_factor("linear", i, 4) for i in range(4)] == [1.0, 0.75, 0.5, 0.25]
    assert [schedule_factor("constant", i, 4) for i in range(4)] == [1.0] * 4
    with pytest.raises(ValueError, match="'cosine'.*constant.*linear"):
        schedule_factor("cosine", 0, 4)


def test_unknown_schedule_is_refused_by_the_config(tiny):
    cfg = tiny()
    with pytest.raises(ConfigError, match="algo.lr_schedule='step'"):
        validate(replace(cfg, algo=replace(cfg.algo, lr_schedule="step")))


def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_linear_schedules_reach_the_optimiser_and_the_loss(tiny, tmp_path):
    cfg = tiny(run_dir=tmp_path / "run")
    cfg = replace(cfg, algo=replace(cfg.algo, lr=1e-3, beta_e=0.1, lr_schedule="linear",
                                    entropy_schedule="linear"))
    train(cfg)
    rows = _rows(tmp_path / "run")
    assert len(rows) == 4  # 128 frames / (2 envs x 16 steps)
    for i, row in enumerate(rows):
        factor = 1 - i / 4
        assert float(row["lr"]) == pytest.approx(1e-3 * factor, rel=1e-12)
        assert float(row["beta_e"]) == pytest.approx(0.1 * factor, rel=1e-12)
        # the entropy term the loss minimised is -beta_e(i) H, H the logged mean entropy
        assert float(row["loss_entropy"]) == pytest.approx(-0.1 * factor * float(row["entropy"]),
                                                           rel=1e-5)


def test_constant_schedules_keep_the_configured_values(tiny, tmp_path):
    cfg = tiny(run_dir=tmp_path / "run")
    cfg = replace(cfg, algo=replace(cfg.algo, lr=1e-3, beta_e=0.1))
    train(cfg)
    for row in _rows(tmp_path / "run"):
        assert float(row["lr"]) == 1e-3
        assert float(row["beta_e"]) == pytest.approx(0.1)
        assert float(row["loss_entropy"]) == pytest.approx(-0.1 * float(row["entropy"]), rel=1e-5)
