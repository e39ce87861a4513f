"""The analyses of trained checkpoints and of the planners, on tiny untrained checkpoints
(wide random weights, no training) and a one-map benchmark file: each command's printed
table, numbers that follow from the setting (a gate at threshold 0 is always open, at 1
never; a policy without messages loses nothing when its gates are held shut), and bad
input refused in one line before any work."""

import csv

import pytest
import torch
import yaml

from ucmar.analysis import (
    gate_persistence,
    gate_precision,
    gate_threshold,
    learning,
    message_ablation,
    message_path_init,
    planner_reference,
)
from ucmar.config import as_dict


def write_run(folder, strategy):
    """``folder`` as a run leaves it for these analyses: ``checkpoint.pt`` and
    ``config.yaml`` of the tiny config's ``strategy``, weights drawn wide."""
    from helpers import untrained_checkpoint

    folder.mkdir(parents=True)
    cfg = untrained_checkpoint(folder, strategy)
    (folder / "config.yaml").write_text(yaml.safe_dump(as_dict(cfg)))
    return folder


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("checkpoint_analyses")
    return {s: write_run(root / f"{s}_s0", s) for s in ("none", "ucmar")}


def rows(text: str) -> list[list[str]]:
    """The cells of every markdown row of ``text`` but the separator lines."""
    return [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines()
            if line.startswith("|") and not line.startswith("|---")]


def test_gate_threshold_rate_falls_with_the_threshold_to_zero(runs, capsys):
    gate_threshold.main([f"runs={runs['ucmar']}", "thresholds=0,0.5,1", "episodes=4"])
    out = capsys.readouterr().out
    table = rows(out)
    assert table[0] == ["run", "tau_g", *gate_threshold.SHOWN]
    per_run = {r[1]: r for r in table[1:4]}
    assert [r[0] for r in table[1:4]] == ["ucmar_s0"] * 3
    rates = [float(per_run[t][2]) for t in ("0", "0.5", "1")]
    assert rates[0] > 0.5 and rates[0] >= rates[1] >= rates[2] == 0.0
    assert per_run["1"][3] == "0.000"  # every gate closed: no messages
    assert table[4] == ["tau_g", *gate_threshold.SHOWN]
    assert table[5][1] == f"{rates[0]:.3f} [{rates[0]:.3f}, {rates[0]:.3f}]"  # one run
    assert "mean over 1 runs" in out


def test_gate_threshold_refuses_bad_input_before_any_work(runs, capsys, tmp_path):
    for argv, words in ([[f"runs={runs['ucmar']}", "thresholds=0.5,1.5"], "thresholds=1.5"],
                        [[f"runs={tmp_path}"], "holds no checkpoint.pt"]):
        with pytest.raises(SystemExit) as exc:
            gate_threshold.main(argv)
        assert exc.value.code == 2 and words in capsys.readouterr().err
    with pytest.raises(ValueError, match="not a student gate"):
        gate_threshold.main([f"runs={runs['none']}", "episodes=2"])


def test_message_ablation_of_a_policy_without_messages_changes_nothing(runs, capsys):
    message_ablation.main([f"runs={runs['none']}", "episodes=4"])
    table = rows(capsys.readouterr().out)
    assert table[0] == ["run", "success_rate on", "success_rate off", "success_rate off - on",
                        "episode_success on", "episode_success off", "episode_success off - on"]
    (row,) = table[1:]
    assert row[0] == "none_s0" and row[1] == row[2] and row[4] == row[5]
    assert row[3] == row[6] == "+0.000 [+0.000, +0.000] n/a"
    with pytest.raises(SystemExit):
        message_ablation.main([f"runs={runs['none']}", "held=ajar"])
    assert "held='ajar' is not valid; expected one of closed, open" in capsys.readouterr().err


def test_message_ablation_held_open_on_a_gated_policy(runs, capsys):
    message_ablation.main([f"runs={runs['ucmar']}", "episodes=4", "held=open",
                           "num_envs=2"])
    table = rows(capsys.readouterr().out)
    assert table[0][1:4] == ["success_rate on", "success_rate open", "success_rate open - on"]
    assert all(0.0 <= float(c) <= 1.0 for c in (table[1][1], table[1][2]))


def test_closed_runs_by_hand():
    gate = torch.tensor([[[1], [0], [0], [1], [0], [0], [0]]]).float()  # (B=1, T=7, N=1)
    informative = torch.tensor([[[True], [True], [True], [True], [True], [False], [True]]])
    # closed at t=1,2 (run of 2, ended by t=3); t=4 and t=6 closed, t=5 skipped: a run of 2
    assert gate_persistence.closed_runs(gate, informative).tolist() == [2.0, 2.0]


def test_gate_persistence_table(runs, capsys):
    gate_persistence.main([f"runs={runs['ucmar']}", "envs=2", "steps=8"])
    out = capsys.readouterr().out
    table = rows(out)
    assert table[0] == ["run", "open rate", "closed run mean", "median", "q90",
                        "a coin's mean (1 / rate)"]
    assert table[1][0] == "ucmar_s0" and 0.0 <= float(table[1][1]) <= 1.0
    assert "2 held-out instances x 8 steps" in out


def test_gate_precision_one_line_per_target(runs, capsys):
    gate_precision.main([f"run={runs['ucmar']}", "envs=2", "steps=8",
                         "percentiles=none,50"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    assert "target dH > " in lines[0] and "dH above its 50th percentile" in lines[1]
    rate = float(lines[0].split("gate rate ")[1].split(",")[0])
    assert 0.0 <= rate <= 1.0 and f"gate rate {rate:.3f}" in lines[1]  # one rollout
    with pytest.raises(SystemExit):
        gate_precision.main([f"run={runs['ucmar']}", "percentiles=none,150"])
    assert "percentiles='150' is not valid" in capsys.readouterr().err


def test_message_path_init_ratio_is_one_with_straight_through(capsys):
    message_path_init.main(["seeds=0", "settings=straight_through/orthogonal", "envs=1",
                            "steps=2"])
    (line,) = capsys.readouterr().out.splitlines()
    assert line.split()[0] == "straight_through/orthogonal" and "seed 0:" in line
    assert float(line.split("|r-1| ")[1].split()[0]) < 1e-5  # the loss sees the acted policy
    with pytest.raises(SystemExit):
        message_path_init.main(["settings=hard/orthogonal"])
    assert "settings='hard/orthogonal' is not valid" in capsys.readouterr().err


def test_planner_reference_solves_a_two_agent_map(tmp_path, capsys):
    from ucmar.integrations.benchmark_files import write_benchmark_files

    experiment = write_benchmark_files(tmp_path / "bench", maps=2, agents=(2,))
    planner_reference.main([f"files={experiment}", "experts=prioritised,pibt", "attempts=1",
                            "maps=1", f"out={tmp_path / 'planners'}"])
    lines = capsys.readouterr().out.splitlines()
    for expert in ("prioritised", "pibt"):  # one row per instance, the policy the expert
        with open(tmp_path / "planners" / expert / "benchmark_results.csv") as f:
            rows = list(csv.DictReader(f))
        assert [(r["policy"], r["num_agents"], r["CSR"], r["refused"]) for r in rows] == [
            (expert, "2", "1.0", "0")]
    assert lines[0].split() == ["file", "expert", "N", "maps", *planner_reference.METRICS]
    for line, expert in zip(lines[1:3], ("prioritised", "pibt")):
        cells = line.split()
        assert cells[1:4] == [expert, "2", "1"]
        assert cells[4] == "1.000" and cells[5] == "1.000" and cells[-1] == "0.0"  # solved
    assert lines[3].startswith("protocol: on_target=")
    assert lines[4].startswith("written to ")
    with pytest.raises(SystemExit):
        planner_reference.main([f"files={tmp_path}/missing.yaml"])
    assert "does not exist" in capsys.readouterr().err


def test_learning_trains_evaluates_and_averages(tmp_path, capsys):
    table = learning.main(["frames=16", "seeds=0", "episodes=2", "strategies=none",
                           "num_threads=1", f"out={tmp_path}", "set=env.num_agents=2",
                           "set=env.size=8", "set=env.max_steps=8", "set=algo.num_envs=2", "set=algo.rollout_steps=8",
                           "set=algo.minibatches=1", "set=algo.epochs=1"])
    out = capsys.readouterr().out
    assert "\n[none seed 0] SR " in out
    assert set(table) >= {"none"} and len(table["none"]["sr"]) == 1
    assert (tmp_path / "none_s0" / "results.json").is_file()
    assert f"  {'none':>15}: SR {table['none']['sr'][0]:.3f}" in out
    for argv, words in ((["strategies=nobody"], "comm='nobody' has no preset"),
                        (["set=algo.nonsense=1"], "'algo.nonsense' is no config key")):
        with pytest.raises(SystemExit):
            learning.main([*argv, f"out={tmp_path}/x"])
        assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
