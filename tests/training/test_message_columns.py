"""Issue 12: the message path's and the teacher's per-iteration columns of metrics.csv."""

import csv
import math
from dataclasses import replace
from pathlib import Path

import pytest

from ucmar.config import comm_preset
from ucmar.training import loop

MESSAGE = ["message_rel_change", "message_kl", "dh_q10", "dh_q50", "dh_q90", "dh_above_eps"]
GATE = ["gate_precision", "gate_recall"]


def rows_of(cfg):
    with open(Path(cfg.run_dir) / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_ucmar_logs_the_message_and_teacher_columns_every_iteration(tiny):
    teacher = replace(comm_preset("ucmar").teacher, weight_half_life=64)
    cfg = tiny(comm=replace(comm_preset("ucmar"), teacher=teacher))
    loop.train(cfg)
    rows = rows_of(cfg)
    assert len(rows) == 4
    for row in rows:
        values = {k: float(row[k]) for k in MESSAGE + GATE}
        assert values["message_rel_change"] > 0 and values["message_kl"] >= 0
        assert values["dh_q10"] <= values["dh_q50"] <= values["dh_q90"]
        assert 0 <= values["dh_above_eps"] <= 1
        assert all(math.isnan(values[k]) or 0 <= values[k] <= 1 for k in GATE)
    # 32 frames per iteration, half-life 64 frames: beta_g = 0.5 ** (frames_before / 64)
    assert [float(r["beta_g"]) for r in rows] == pytest.approx([1.0, 0.5 ** 0.5, 0.5,
                                                                 0.5 ** 1.5])


def test_a_strategy_without_teacher_logs_the_message_columns_only(tiny):
    cfg = tiny(comm=comm_preset("nearest"))
    loop.train(cfg)
    row = rows_of(cfg)[0]
    assert all(k in row for k in MESSAGE) and not any(k in row for k in GATE)


def test_the_advantage_target_trains_and_scores_the_gate_on_the_rollout(tiny):
    # the target reads the rollout's advantage: the statistics run after GAE, so the gate's
    # precision and recall against it are logged as for the entropy targets
    teacher = replace(comm_preset("ucmar").teacher, target="advantage")
    cfg = tiny(comm=replace(comm_preset("ucmar"), teacher=teacher))
    loop.train(cfg)
    rows = rows_of(cfg)
    assert len(rows) == 4
    assert all(math.isfinite(float(r["loss_gate"])) for r in rows)
    assert any(0 <= float(r[k]) <= 1 for r in rows for k in GATE)
