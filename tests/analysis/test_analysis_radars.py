"""Fig. 4 and Fig. 6 (strategies, prior_methods) on synthetic runs with known numbers."""

import csv
import math

import numpy as np
import pytest
import scipy.stats

from ucmar.analysis import prior_methods, strategies
from ucmar.analysis.radar import RADAR_FLOOR, RADAR_METRICS

# per method: a base level and how good it is (0 worst .. 1 best) on every metric
QUALITY = {"none": 0.0, "always": 0.5, "random@0.5": 0.25, "random@0.25": 0.1, "ucmar": 1.0}


def episodes_for(quality, seed):
    """4 episodes whose metrics all improve with ``quality``; seeds shift them a little."""
    rng = np.random.default_rng(seed)
    noise = rng.uniform(-0.02, 0.02, 4)
    sr = np.clip(0.3 + 0.6 * quality + noise, 0, 1)
    return {"success_rate": sr.tolist(),
            "episode_success": [1.0 if quality > 0.9 else 0.0, 1.0, 0.0, 0.0] if quality > 0.4
            else [0.0, 0.0, 0.0, 1.0 if quality > 0.2 else 0.0],
            "sum_of_costs": (400 - 200 * quality + 10 * noise).tolist(),
            "makespan": (60 - 30 * quality + noise).tolist(),
            "collisions": (20 - 15 * quality + noise).tolist(),
            "gate_rate": [quality] * 4, "messages_per_agent_step": [2 * quality] * 4}


@pytest.fixture
def radar_runs(make_run):
    truth = {}
    for method, q in QUALITY.items():
        strategy, _, p = method.partition("@")
        for seed in range(3):
            eps = episodes_for(q, seed + 10 * len(truth))
            truth.setdefault(("random", method), {})[seed] = eps
            make_run(strategy, "random", seed, eps, gate_p=float(p or 0.5),
                     references={"astar": {"success_rate": [1.0] * 4}})
    # mazes: only two methods, one seed each; always has no collisions column values
    make_run("none", "mazes", 0, {"success_rate": [0.2, 0.4], "collisions": [math.nan] * 2})
    make_run("ucmar", "mazes", 0, {"success_rate": [0.6, 0.8], "collisions": [math.nan] * 2})
    return truth


def read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def expected(truth, method, metric, bounds):
    per_seed = [np.mean(eps[metric]) for eps in truth["random", method].values()]
    m = np.mean(per_seed)
    half = scipy.stats.t.ppf(0.975, 2) * np.std(per_seed, ddof=1) / math.sqrt(3)
    return m, max(m - half, bounds[0]), min(m + half, bounds[1])


def test_strategies_table_holds_mean_of_seed_means_and_t_interval(radar_runs, make_run, tmp_path):
    out = tmp_path / "fig4"
    res = strategies.main([f"runs={make_run.root}", f"out={out}"])
    rows = read(out / "strategies.csv")
    assert {r["method"] for r in rows if r["family"] == "random"} == {
        "none", "always", "random@0.5", "ucmar"}  # random@0.25 is not a default method
    for method in ("ucmar", "none", "random@0.5"):
        for metric, bounds in (("success_rate", (0, 1)), ("sum_of_costs", (0, math.inf))):
            row = next(r for r in rows if r["family"] == "random" and r["method"] == method
                       and r["metric"] == metric)
            m, lo, hi = expected(radar_runs, method, metric, bounds)
            assert float(row["mean"]) == pytest.approx(m)
            assert float(row["low"]) == pytest.approx(lo)
            assert float(row["high"]) == pytest.approx(hi)
            assert row["n_seeds"] == "3" and row["episodes_per_seed"] == "4"
    md = (out / "strategies.md").read_text()
    m, lo, hi = expected(radar_runs, "ucmar", "success_rate", (0, 1))
    assert f"{m:.3f} [{lo:.3f}, {hi:.3f}]" in md
    assert "per-seed means" in md and "95% Student-t" in md
    assert "seeds: 3, episodes/seed: 4" in md
    assert (out / "strategies.png").stat().st_size > 10_000
    # references are listed in the table but not drawn
    assert "astar (reference, not in the radar)" in md
    assert res["png"] is not None


def test_radar_orientation_best_method_outermost_on_every_axis(radar_runs, make_run, tmp_path):
    out = tmp_path / "fig4"
    strategies.main([f"runs={make_run.root}", f"out={out}", "families=random"])
    rows = [r for r in read(out / "strategies.csv") if r["family"] == "random"]
    score = {(r["method"], r["metric"]): float(r["radar_score"]) for r in rows}
    for metric in RADAR_METRICS:
        assert score["ucmar", metric] == 1.0, metric  # best on every metric: outer ring
    for metric in ("sum_of_costs", "makespan", "collisions"):  # lower is better: inverted
        assert score["none", metric] == pytest.approx(RADAR_FLOOR)
        assert score["ucmar", metric] > score["always", metric] > score["random@0.5", metric]
    assert score["none", "success_rate"] == pytest.approx(RADAR_FLOOR)


def test_missing_methods_and_values_are_noted_not_fatal(radar_runs, make_run, tmp_path):
    out = tmp_path / "fig4"
    res = strategies.main([f"runs={make_run.root}", f"out={out}",
                           "families=random,mazes,warehouse"])
    md = (out / "strategies.md").read_text()
    assert "family 'warehouse': no runs found, skipped" in md
    assert "family 'mazes': method 'always' has no runs, left out" in md
    assert "family 'mazes': ucmar has no value for collisions" in md
    mazes = [r for r in res["rows"] if r["family"] == "mazes" and r["metric"] == "success_rate"]
    assert {r["method"]: r["mean"] for r in mazes} == pytest.approx({"none": 0.3, "ucmar": 0.7})
    assert mazes[0]["n_seeds"] == 1 and mazes[0]["low"] == mazes[0]["mean"]  # n=1: no interval


def test_random_rate_is_selectable(radar_runs, make_run, tmp_path):
    res = strategies.main([f"runs={make_run.root}", f"out={tmp_path}", "families=random",
                           "methods=random@0.25,random(0.5)"])
    assert {r["method"] for r in res["rows"]} == {"random@0.25", "random@0.5"}


def test_prior_methods_labels_mappo_and_notes_missing_baselines(radar_runs, make_run, tmp_path):
    out = tmp_path / "fig6"
    res = prior_methods.main([f"runs={make_run.root}", f"out={out}"])
    md = (out / "prior_methods.md").read_text()
    assert "none (MAPPO)" in md
    assert "method 'ic3net' has no runs" in md and "method 'tarmac' has no runs" in md
    assert {r["method"] for r in res["rows"]} == {"ucmar", "none"}
    assert (out / "prior_methods.png").is_file()


def test_no_runs_writes_a_note(tmp_path):
    res = strategies.main([f"runs={tmp_path / 'none'}", f"out={tmp_path / 'o'}"])
    assert res["png"] is None and "no run directories" in (tmp_path / "o" / "strategies.md"
                                                            ).read_text()
