"""Run discovery, seed aggregation, intervals and radar orientation on hand-made numbers."""

import math

import numpy as np
import pytest
import scipy.stats

from ucmar.analysis.aggregate import aggregate_eval, aggregate_seed_values
from ucmar.analysis.cli import boolean, csv_list, make_parser, parse_args
from ucmar.analysis.methods import method_id, method_label, parse_method
from ucmar.analysis.radar import RADAR_FLOOR, radar_axis_labels, radar_scores
from ucmar.analysis.report import fmt_agg
from ucmar.analysis.runs import find_runs


def t_interval(values, bounds=(-math.inf, math.inf)):
    """The 95% Student-t interval, computed independently of ucmar."""
    x = np.asarray(values, dtype=float)
    half = scipy.stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return x.mean(), max(x.mean() - half, bounds[0]), min(x.mean() + half, bounds[1])


def test_find_runs_recurses_globs_and_ignores_eval_folders(make_run):
    a = make_run("ucmar", "random", 0, {"success_rate": [1.0]})
    make_run("none", "mazes", 1, {"success_rate": [0.0]})
    (a / "eval" / "mazes_n8").mkdir(parents=True)
    (a / "eval" / "mazes_n8" / "eval_summary.json").write_text("{}")
    runs = find_runs(str(make_run.root))
    assert [(r.strategy, r.family, r.seed) for r in runs] == [("none", "mazes", 1),
                                                             ("ucmar", "random", 0)]
    assert len(find_runs(str(make_run.root / "comm=ucmar*"))) == 1
    assert len(find_runs([str(a / "results.json"), str(a)])) == 1  # each run once
    assert find_runs(str(make_run.root / "nothing")) == []


def test_method_ids_keep_the_random_rate_apart():
    assert method_id("random", 0.25) == "random@0.25"
    assert method_id("ucmar", 0.5) == "ucmar"
    assert parse_method("random") == "random@0.5"
    assert parse_method("random(0.75)") == parse_method("random@0.75") == "random@0.75"
    assert method_label("random@0.25") == "random (p=0.25)"
    assert method_label("none", mappo=True) == "none (MAPPO)"


def test_per_seed_means_then_t_interval_across_seeds(make_run):
    per_episode = {0: [0.5, 1.0, 0.75, 0.25], 1: [1.0, 1.0, 0.5, 0.5], 2: [0.0, 0.5, 0.25, 0.25]}
    soc = {0: [10.0, 20.0, 30.0, 40.0], 1: [12.0, 14.0, 16.0, 18.0], 2: [50.0, 50.0, 60.0, 80.0]}
    for s in per_episode:
        make_run("ucmar", "random", s, {"success_rate": per_episode[s], "sum_of_costs": soc[s]})
    runs = find_runs(str(make_run.root))
    agg = aggregate_eval(runs, ["success_rate", "sum_of_costs"])
    seed_means = [np.mean(v) for v in per_episode.values()]  # 0.625, 0.75, 0.25
    mean, low, high = t_interval(seed_means, (0.0, 1.0))
    a = agg["success_rate"]
    assert (a.n_seeds, a.episodes, a.episodes_per_seed) == (3, 12, "4")
    assert a.mean == pytest.approx(mean) == pytest.approx(1.625 / 3)
    assert a.low == pytest.approx(low) and a.high == pytest.approx(high)
    assert a.low == 0.0  # the t interval reaches below 0 and is clipped to SR's bounds
    m2, l2, h2 = t_interval([np.mean(v) for v in soc.values()], (0.0, math.inf))
    b = agg["sum_of_costs"]
    assert (b.mean, b.low, b.high) == pytest.approx((m2, l2, h2))


def test_runs_of_the_same_seed_are_pooled_not_double_counted(make_run):
    make_run("ucmar", "random", 0, {"success_rate": [1.0, 0.0]}, name="a")
    make_run("ucmar", "random", 0, {"success_rate": [1.0, 1.0]}, name="b")
    make_run("ucmar", "random", 1, {"success_rate": [0.0, 0.0]}, name="c")
    agg = aggregate_eval(find_runs(str(make_run.root)), ["success_rate"])["success_rate"]
    assert agg.n_seeds == 2 and agg.mean == pytest.approx((0.75 + 0.0) / 2)


def test_nan_values_are_dropped_and_all_nan_gives_no_value(make_run):
    make_run("ucmar", "random", 0, {"success_rate": [1.0, math.nan], "gate_rate": [math.nan] * 2})
    make_run("ucmar", "random", 1, {"success_rate": [0.5, 0.5], "gate_rate": [math.nan] * 2})
    agg = aggregate_eval(find_runs(str(make_run.root)), ["success_rate", "gate_rate"])
    assert agg["success_rate"].mean == pytest.approx(0.75)
    assert agg["gate_rate"].n_seeds == 0 and math.isnan(agg["gate_rate"].mean)
    assert fmt_agg(agg["gate_rate"]) == "n/a"


def test_one_seed_gives_the_mean_alone():
    a = aggregate_seed_values({3: 0.4}, "success_rate", episodes=8)
    assert (a.mean, a.low, a.high, a.n_seeds, a.episodes_per_seed) == (0.4, 0.4, 0.4, 1, "8")


def test_radar_best_method_is_outermost_and_lower_is_better_inverted():
    metrics = ["success_rate", "sum_of_costs", "collisions"]
    values = {"best": {"success_rate": 0.9, "sum_of_costs": 100.0, "collisions": 1.0},
              "mid": {"success_rate": 0.6, "sum_of_costs": 150.0, "collisions": 5.0},
              "worst": {"success_rate": 0.3, "sum_of_costs": 200.0, "collisions": 9.0}}
    s = radar_scores(values, metrics)
    assert all(s["best"][m] == 1.0 for m in metrics)
    assert all(s["worst"][m] == pytest.approx(RADAR_FLOOR) for m in metrics)
    f = RADAR_FLOOR
    # higher is better: (v - min) / (max - min); lower is better: (max - v) / (max - min)
    assert s["mid"]["success_rate"] == pytest.approx(f + (1 - f) * (0.6 - 0.3) / 0.6)
    assert s["mid"]["sum_of_costs"] == pytest.approx(f + (1 - f) * (200 - 150) / 100)
    assert s["mid"]["collisions"] == pytest.approx(f + (1 - f) * (9 - 5) / 8)
    # the method with the LOWEST cost sits outermost on the cost axes
    assert s["best"]["sum_of_costs"] > s["mid"]["sum_of_costs"] > s["worst"]["sum_of_costs"]


def test_radar_ties_and_missing_values():
    s = radar_scores({"a": {"makespan": 5.0, "success_rate": math.nan},
                        "b": {"makespan": 5.0, "success_rate": 0.5}},
                       ["makespan", "success_rate"])
    assert s["a"]["makespan"] == s["b"]["makespan"] == 1.0
    assert math.isnan(s["a"]["success_rate"]) and s["b"]["success_rate"] == 1.0
    labels = radar_axis_labels({"a": {"makespan": 9.0}, "b": {"makespan": 3.0}}, ["makespan"])
    assert labels == ["Makespan\n9 -> 3"]  # worst -> best: lower is better


def test_key_value_and_dashed_arguments():
    p = make_parser("x", "doc")
    p.add_argument("--families", type=csv_list, default=None)
    a = parse_args(p, ["runs=/tmp/a=b,c", "out=o", "--runs", "d", "families=random,mazes"])
    assert a.runs == ["/tmp/a=b,c", "d"] and a.out == "o"
    assert a.families == ["random", "mazes"]
    assert boolean("false") is False and boolean("True") is True
