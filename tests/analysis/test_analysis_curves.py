"""Fig. 3 (uncertainty) and Fig. 5 (cost_utility) on synthetic runs with known numbers."""

import csv
import math

import numpy as np
import pytest
import scipy.stats

from ucmar.analysis import cost_utility, uncertainty


def read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------- Fig. 5


@pytest.fixture
def cost_runs(make_run):
    es = {"ucmar": [[1, 1, 0, 1], [1, 0, 0, 1], [1, 1, 1, 1]],
          "always": [[1, 1, 1, 0], [0, 1, 0, 1], [1, 1, 0, 0]],
          "none": [[0, 0, 1, 0], [0, 0, 0, 0], [1, 0, 0, 0]]}
    gate = {"ucmar": [0.4, 0.5, 0.45], "always": [1.0, 1.0, 1.0], "none": [0.0, 0.0, 0.0]}
    msgs = {"ucmar": [1.0, 1.2, 1.1], "always": [3.0, 2.5, 2.8], "none": [0.0, 0.0, 0.0]}
    for m in es:
        for s in range(3):
            make_run(m, "warehouse", s, {"episode_success": [float(x) for x in es[m][s]],
                                         "gate_rate": [gate[m][s]] * 4,
                                         "messages_per_agent_step": [msgs[m][s]] * 4})
    for s, p in enumerate((0.25, 0.75)):
        make_run("random", "warehouse", s, {"episode_success": [0.0, 1.0],
                                            "gate_rate": [p, p], "messages_per_agent_step":
                                            [4 * p, 4 * p]}, gate_p=p)
    # tarmac reaches all agents: no neighbour list, the metric writes 0 messages
    make_run("tarmac", "warehouse", 0, {"episode_success": [1.0, 0.0], "gate_rate": [1.0, 1.0],
                                        "messages_per_agent_step": [0.0, 0.0]})
    return es, gate, msgs


def test_cost_utility_means_intervals_and_both_costs(cost_runs, make_run, tmp_path):
    es, gate, msgs = cost_runs
    out = tmp_path / "fig5"
    res = cost_utility.main([f"runs={make_run.root}", f"out={out}"])
    rows = {(r["method"], r["metric"]): r for r in read(out / "cost_utility.csv")}
    assert {m for m, _ in rows} == {"ucmar", "always", "none", "random@0.25", "random@0.75",
                                    "tarmac"}
    per_seed = [np.mean(x) for x in es["ucmar"]]  # 0.75, 0.5, 1.0
    half = scipy.stats.t.ppf(0.975, 2) * np.std(per_seed, ddof=1) / math.sqrt(3)
    r = rows["ucmar", "episode_success"]
    assert float(r["mean"]) == pytest.approx(0.75)
    assert float(r["low"]) == pytest.approx(0.75 - half)
    assert float(r["high"]) == pytest.approx(min(1.0, 0.75 + half))
    assert float(rows["ucmar", "gate_rate"]["mean"]) == pytest.approx(0.45)
    assert float(rows["always", "messages_per_agent_step"]["mean"]) == pytest.approx(
        np.mean(msgs["always"]))
    assert float(rows["random@0.75", "gate_rate"]["mean"]) == 0.75
    # tarmac's zero messages are not a measurement: left out, with a note
    assert rows["tarmac", "messages_per_agent_step"]["mean"] == "nan"  # run_files: NaN is nan
    assert float(rows["tarmac", "gate_rate"]["mean"]) == 1.0
    md = (out / "cost_utility.md").read_text()
    assert "tarmac: messages_per_agent_step is not measured" in md
    assert "gate rate" in md and "messages per agent-step" in md and "CommCost" in md
    points = read(out / "cost_utility_points.csv")
    assert len(points) == 3 * 3 * 4 + 2 * 2 + 2
    assert res["png"].stat().st_size > 10_000


def test_cost_utility_skips_missing_family(cost_runs, make_run, tmp_path):
    res = cost_utility.main([f"runs={make_run.root}", f"out={tmp_path}",
                             "families=mazes,warehouse", "methods=ucmar,nearest"])
    assert "family 'mazes': no runs found, skipped" in res["notes"]
    assert "family 'warehouse': method 'nearest' has no runs, left out" in res["notes"]
    assert {r["method"] for r in res["rows"]} == {"ucmar"}


# --------------------------------------------------------------------------- Fig. 3


def training_rows(seed, n=10, with_dh=True):
    rows = []
    for i in range(n):
        row = {"iteration": i, "frames": 256 * (i + 1), "agent_steps": 2048 * (i + 1),
               "gate_rate": 0.3 + 0.01 * seed + 0.01 * i,
               "value_uncertainty": 1.0 / (i + 1) + seed}
        if with_dh:
            row["entropy_reduction"] = (0.1 * (seed + 1) if i == 2 else 0.001 * seed)
        rows.append(row)
    rows[4]["gate_rate"] = math.nan  # a missing entry is skipped
    return rows


def test_uncertainty_curves_and_final_values(make_run, tmp_path):
    for s in range(3):
        make_run("ucmar", "random", s, {"success_rate": [1.0]}, training=training_rows(s))
        make_run("none", "random", s, {"success_rate": [1.0]},
                 training=training_rows(s, with_dh=False))
    out = tmp_path / "fig3"
    res = uncertainty.main([f"runs={make_run.root}", f"out={out}"])
    curves = read(out / "uncertainty.csv")
    c = {(r["method"], r["quantity"], float(r["x"])): r for r in curves}
    # frames 768 (i=2): dH = 0.1, 0.2, 0.3 over the three seeds
    r = c["ucmar", "entropy_reduction", 768.0]
    assert float(r["mean"]) == pytest.approx(0.2)
    assert (float(r["min"]), float(r["max"])) == pytest.approx((0.1, 0.3))
    half = scipy.stats.t.ppf(0.975, 2) * 0.1 / math.sqrt(3)
    assert (float(r["low"]), float(r["high"])) == pytest.approx((0.2 - half, 0.2 + half))
    assert ("ucmar", "gate_rate", 256.0 * 5) not in c  # NaN at i=4 in every seed
    assert ("none", "entropy_reduction", 768.0) not in c  # none does not log dH
    final = {(r["method"], r["quantity"]): r for r in read(out / "uncertainty_final.csv")}
    # last 10% of 10 iterations = the last one: gate 0.39 + 0.01 s
    g = final["ucmar", "gate_rate"]
    assert float(g["final_mean"]) == pytest.approx(0.40)
    assert g["n_seeds"] == "3"
    dh = final["ucmar", "entropy_reduction"]
    assert float(dh["peak"]) == pytest.approx(0.2) and float(dh["peak_at"]) == 768.0
    md = (out / "uncertainty.md").read_text()
    assert "min-max over seeds" in md and "95% Student-t" in md
    assert res["png"].stat().st_size > 10_000


def test_uncertainty_smoothing_and_agent_steps(make_run, tmp_path):
    make_run("ucmar", "mazes", 0, {"success_rate": [1.0]}, training=training_rows(0))
    res = uncertainty.main([f"runs={make_run.root}", f"out={tmp_path}", "smooth=2",
                            "x=agent_steps", "methods=ucmar,always"])
    c = {(r["quantity"], r["x"]): r for r in res["curves"]}
    # trailing mean over 2 rows of value_uncertainty 1/(i+1): at i=1 (1 + 1/2) / 2
    assert c["value_uncertainty", 4096.0]["mean"] == pytest.approx(0.75)
    assert "family 'mazes': method 'always' has no runs, left out" in res["notes"]


def test_uncertainty_without_metrics_csv_does_not_crash(make_run, tmp_path):
    make_run("ucmar", "random", 0, {"success_rate": [1.0]})
    res = uncertainty.main([f"runs={make_run.root}", f"out={tmp_path}"])
    assert res["png"] is None and "nothing to plot" in res["notes"]
