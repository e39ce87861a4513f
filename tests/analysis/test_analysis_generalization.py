"""Fig. 7 / Table 1 (generalization) from hand-written eval folders, and env scaling."""

import csv
import json
import math

import numpy as np
import pytest
import scipy.stats

from ucmar.analysis import generalization as G
from ucmar.analysis.radar import RADAR_FLOOR
from ucmar.analysis.runs import Run


def write_eval(run_dir, env, strategy, episodes, n_episodes, seed=0, name=None):
    """What ``python -m ucmar.evaluate`` writes, by hand."""
    d = run_dir / "eval" / (name or f"{env['family']}_n{env['num_agents']}")
    d.mkdir(parents=True)
    (d / "eval_summary.json").write_text(json.dumps({
        "strategy": strategy, "eval_env": env, "episodes": n_episodes, "eval_seed": seed,
        "greedy": False}))
    with open(d / "eval_episodes.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["policy", "episode", *episodes])
        w.writeheader()
        for j in range(n_episodes):
            w.writerow({"policy": strategy, "episode": j, **{k: v[j] for k, v in episodes.items()}})
    return d


def test_ood_env_is_the_target_preset_with_the_trained_agent_count(make_run):
    run = Run.load(make_run("ucmar", "warehouse", 0, {"success_rate": [1.0]}, num_agents=6))
    env = G.ood_env(run, "mazes")
    # conf/env/mazes.yaml: 13x13 mazes; the horizon is EnvConfig's default (64)
    assert (env["family"], env["num_agents"], env["size"], env["max_steps"]) == (
        "mazes", 6, 13, 64)


def test_ood_env_keeps_what_the_network_reads(make_run):
    """A guided policy with a 7x7 view is evaluated with guidance and that view elsewhere
    (else its checkpoint cannot run there); the map and horizon stay the target's."""
    run = Run.load(make_run("ucmar", "warehouse", 0, {"success_rate": [1.0]},
                            env={"observation": "guided", "obs_radius": 3, "max_steps": 96}))
    env = G.ood_env(run, "random")
    assert (env["family"], env["observation"], env["obs_radius"], env["size"],
            env["max_steps"], env["num_agents"]) == ("random", "guided", 3, 12, 64, 8)


def test_scaled_env_keeps_agent_density(make_run):
    run = Run.load(make_run("ucmar", "random", 0, {"success_rate": [1.0]}))  # 12x12, 8 agents
    env = G.scaled_env(run, 32)
    assert (env["num_agents"], env["size"], env["max_steps"]) == (32, 24, 128)
    assert G.scaled_env(run, 8) == G.normalise_env(run.env)
    kept = G.scaled_env(run, 64, "keep")
    assert (kept["size"], kept["max_steps"], kept["num_agents"]) == (12, 64, 64)
    wh = Run.load(make_run("ucmar", "warehouse", 0, {"success_rate": [1.0]}))  # medium
    env = G.scaled_env(wh, 32)  # f = 2: shelf rows 3 -> 6, cols 3 -> 6, margin 2 -> 4
    assert env["size"] is None and env["max_steps"] == 128
    assert {k: env["map_options"][k] for k in ("num_shelf_rows", "num_shelf_cols",
                                               "side_margin")} == {
        "num_shelf_rows": 6, "num_shelf_cols": 6, "side_margin": 4}
    from ucmar.envs.maps import generate

    generate("warehouse", 32, 0, None, **env["map_options"])  # 32 agents fit


@pytest.fixture
def ood_runs(make_run):
    """Trained on warehouse: ucmar and none, 2 seeds; cached evaluations on mazes."""
    truth = {}
    for m, base in (("ucmar", 0.8), ("none", 0.4)):
        for s in range(2):
            d = make_run(m, "warehouse", s, {"success_rate": [0.5, 0.5]})
            run = Run.load(d)
            eps = {"success_rate": [base + 0.1 * s, base - 0.1 * s + 0.05, base],
                   "episode_success": [1.0, 0.0, 1.0], "sum_of_costs": [100.0, 120.0, 90.0],
                   "makespan": [30.0, 20.0, 25.0], "collisions": [3.0, 1.0, 2.0]}
            if m == "none":
                eps["collisions"] = [9.0, 9.0, 9.0]
            truth[m, s] = eps
            write_eval(d, G.ood_env(run, "mazes"), m, eps, 3)
            if m == "ucmar":  # zero-shot: 8 (trained) and 16 agents
                for n, sr in ((8, [1.0, 0.5, 0.75]), (16, [0.5, 0.5, 0.25 + 0.25 * s])):
                    write_eval(d, G.scaled_env(run, n), m,
                               {"success_rate": sr, "episode_success": [1.0, 0.0, 0.0]}, 3,
                               name=f"scale_{n}")
    return truth


def test_ood_table_and_radar_from_cached_evaluations(ood_runs, make_run, tmp_path):
    out = tmp_path / "fig7"
    res = G.main([f"runs={make_run.root}", f"out={out}", "evaluate=false", "episodes=3",
                  "targets=random,mazes", "agents=8,16,32"])
    rows = {(r["method"], r["metric"]): r for r in res["ood_rows"]}
    per_seed = [np.mean(ood_runs["ucmar", s]["success_rate"]) for s in range(2)]
    half = scipy.stats.t.ppf(0.975, 1) * np.std(per_seed, ddof=1) / math.sqrt(2)
    r = rows["ucmar", "success_rate"]
    assert r["train_family"] == "warehouse" and r["eval_family"] == "mazes"
    assert r["mean"] == pytest.approx(np.mean(per_seed))
    assert r["low"] == pytest.approx(max(0.0, np.mean(per_seed) - half))
    assert r["n_seeds"] == 2
    assert rows["ucmar", "collisions"]["radar_score"] == 1.0  # 2 < 9 collisions: outer
    assert rows["none", "collisions"]["radar_score"] == pytest.approx(RADAR_FLOOR)
    md = (out / "generalization.md").read_text()
    assert "trained on warehouse, evaluated on mazes" in md
    # no cached evaluation on random and evaluate=false: skipped with a note
    assert "OOD warehouse -> random: ucmar seed 0 skipped: no matching evaluation" in md
    assert (out / "generalization_ood.png").is_file()


def test_scaling_table_with_intervals_and_missing_counts(ood_runs, make_run, tmp_path):
    out = tmp_path / "t1"
    res = G.main([f"runs={make_run.root}", f"out={out}", "evaluate=false", "episodes=3",
                  "parts=scaling", "agents=8,16,32"])
    sr = {r["num_agents"]: r for r in res["scaling_rows"] if r["metric"] == "success_rate"}
    assert set(sr) == {8, 16}  # nothing cached for 32
    assert sr[8]["mean"] == pytest.approx(0.75) and sr[8]["zero_shot"] is False
    per_seed = [np.mean([0.5, 0.5, 0.25 + 0.25 * s]) for s in range(2)]
    half = scipy.stats.t.ppf(0.975, 1) * np.std(per_seed, ddof=1) / math.sqrt(2)
    assert sr[16]["mean"] == pytest.approx(np.mean(per_seed)) and sr[16]["zero_shot"]
    assert sr[16]["high"] == pytest.approx(np.mean(per_seed) + half)
    md = (out / "generalization.md").read_text()
    assert f"{np.mean(per_seed):.3f} [" in md
    assert "scaling warehouse ucmar N=32 seed 0 skipped" in md
    assert (out / "generalization_scaling.png").is_file()
    assert "ood_rows" not in res


def test_a_cached_evaluation_must_match_episodes_and_seed(ood_runs, make_run, tmp_path):
    res = G.main([f"runs={make_run.root}", f"out={tmp_path}", "evaluate=false", "episodes=4",
                  "parts=ood", "targets=mazes"])
    assert res["ood_rows"] == [] and res["ood_png"] is None
