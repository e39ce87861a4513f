"""The paired random-gate control on tiny checkpoints (untrained, wide random weights):
an always-open gate gives three identical modes and exactly zero differences, the
Bernoulli mode runs at the measured rate, env overrides and benchmark files, and bad
input refused by name before any work."""

import csv
import json
import subprocess
import sys

import pytest
from helpers import tiny_benchmark_file

from ucmar.analysis import gate_control as G
from ucmar.config import ConfigError
from ucmar.metrics import paired_difference

PER_EPISODE = ("success_rate", "episode_success", "sum_of_costs", "collisions", "gate_rate",
               "messages_per_agent_step")


def write_checkpoint(folder, strategy):
    """``folder/checkpoint.pt``: the tiny config's ``strategy``, weights drawn wide so that
    gates and actions vary with the view."""
    from helpers import untrained_checkpoint

    folder.mkdir(parents=True)
    untrained_checkpoint(folder, strategy)
    return folder / "checkpoint.pt"


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("gate_control")
    return {s: write_checkpoint(root / s, s) for s in ("always", "ucmar")}


def by_mode(rows, actions):
    return {m: [r for r in rows if r["actions"] == actions and r["mode"] == m] for m in G.MODES}


def strip(row):
    return {k: v for k, v in row.items() if k not in ("mode", "gate")}


def test_an_always_open_gate_gives_three_identical_modes_and_zero_differences(checkpoints,
                                                                               tmp_path):
    s = G.main([f"checkpoint={checkpoints['always']}", "episodes=4", "num_envs=2",
                f"out={tmp_path}"])
    for actions in G.ACTIONS:
        modes = by_mode(s["rows"], actions)
        assert len(modes["own"]) == 4
        assert [strip(r) for r in modes["own"]] == [strip(r) for r in modes["random"]] \
            == [strip(r) for r in modes["open"]]
        summary = s["summary"][actions]
        assert summary["rate"] == 1.0 and summary["modes"]["random"]["gate"] == "bernoulli(p=1)"
        for name in ("own-random", "own-open"):
            for metric, d in summary["differences"][name].items():
                assert tuple(d) == (0.0, 0.0, 0.0, "n/a"), (name, metric)
            assert summary["identical_episodes"][name] == 4
    with open(tmp_path / G.EPISODES_CSV, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 3 * 4 and set(PER_EPISODE) <= set(rows[0])
    saved = json.loads((tmp_path / G.SUMMARY_JSON).read_text())
    assert saved["summary"]["greedy"]["differences"]["own-open"]["success_rate"] == [
        0.0, 0.0, 0.0, "n/a"]
    assert "paired Student-t" in saved["interval"]
    table = (tmp_path / G.TABLE_MD).read_text()
    assert table.count("| sampled | own-random |") == 1 and "bernoulli(p=1)" in table
    assert table.count("| 4 of 4 |") == 4  # both differences, both kinds of actions


def test_the_paired_difference_of_identical_columns_is_exactly_zero():
    values = [0.25, 0.5, 1.0, 0.0, 0.75]
    assert paired_difference(values, list(values)) == (0.0, 0.0, 0.0, "n/a")
    mean, low, high, _ = paired_difference([v + d for v, d in zip(values, (0, .1, .2, .1, 0))],
                                           values)
    assert low < mean < high and mean == pytest.approx(0.08)


def test_the_random_mode_runs_at_the_own_gate_measured_rate(checkpoints, tmp_path):
    run = G.prepare(checkpoints["ucmar"], episodes=24, num_envs=8)
    s = G.gate_control(run, actions=["sampled"])
    summary = s["summary"]["sampled"]
    own = by_mode(s["rows"], "sampled")["own"]
    rate = sum(r["gate_rate"] for r in own) / len(own)
    assert 0.05 < rate < 0.95 and summary["rate"] == pytest.approx(rate)
    assert summary["modes"]["random"]["gate"] == f"bernoulli(p={rate:.3g})"
    # 24 episodes x 4 agents x up to 20 steps: the measured Bernoulli rate is near p
    assert summary["modes"]["random"]["gate_rate"][0] == pytest.approx(rate, abs=0.06)
    assert summary["modes"]["open"]["gate_rate"][0] == 1.0
    assert abs(summary["differences"]["own-random"]["gate_rate"][0]) < 0.06
    # a gate open on about half the agent-steps against every gate open: wide random
    # weights make the message change actions, so some episodes end otherwise
    assert summary["identical_episodes"]["own-open"] < 24


def test_env_overrides_and_one_action_kind(checkpoints, tmp_path):
    s = G.main([f"checkpoint={checkpoints['always']}", "episodes=2", "num_envs=2",
                "actions=greedy", "modes=own,open", "env.max_steps=8", "num_agents=3",
                f"out={tmp_path}"])
    assert list(s["summary"]) == ["greedy"]
    assert list(s["summary"]["greedy"]["modes"]) == ["own", "open"]
    assert list(s["summary"]["greedy"]["differences"]) == ["own-open"]
    assert s["env"]["max_steps"] == 8 and s["env"]["num_agents"] == 3
    assert max(r["episode_length"] for r in s["rows"]) <= 8


def test_a_benchmark_file_scores_isr_and_csr_per_instance(checkpoints, tmp_path):
    path = tiny_benchmark_file(tmp_path / "bench")
    s = G.main([f"checkpoint={checkpoints['always']}", f"benchmark={path}", "num_envs=4",
                "benchmark_agents=3", "actions=sampled", f"out={tmp_path / 'out'}"])
    modes = by_mode(s["rows"], "sampled")
    assert len(modes["own"]) == 2 * 2  # maps x seeds, at 3 agents
    assert {"ISR", "CSR", "map_name", "num_agents", "seed"} <= set(modes["own"][0])
    assert [strip(r) for r in modes["own"]] == [strip(r) for r in modes["random"]]
    assert set(s["summary"]["sampled"]["differences"]["own-open"]) == set(G.BENCHMARK_METRICS)
    assert s["benchmark"]["map_names"] == ["room", "open"]
    # several agent counts: the own gate's rate differs by count, so no random gate then
    with pytest.raises(ConfigError, match=r"benchmark_agents=\[2, 3\] holds several agent counts"):
        G.main([f"checkpoint={checkpoints['always']}", f"benchmark={path}",
                f"out={tmp_path / 'never'}"])
    both = G.main([f"checkpoint={checkpoints['always']}", f"benchmark={path}", "num_envs=4",
                   "modes=own,open", "actions=sampled", f"out={tmp_path / 'both'}"])
    assert len(by_mode(both["rows"], "sampled")["own"]) == 2 * 2 * 2  # x agent counts


def test_under_the_shield_no_mode_bumps_into_an_agent(checkpoints, tmp_path):
    path = tiny_benchmark_file(tmp_path / "bench")  # soft collisions
    args = [f"checkpoint={checkpoints['ucmar']}", f"benchmark={path}", "num_envs=4",
            "benchmark_agents=3", "actions=sampled"]
    s = G.main([*args, "shield=pibt", f"out={tmp_path / 'shielded'}"])
    assert s["shield"] == "pibt"
    assert {r["collisions"] for r in s["rows"]} == {0.0}
    assert {r["obstacle_bumps"] for r in s["rows"]} == {0.0}
    plain = G.main([*args, f"out={tmp_path / 'plain'}"])
    assert plain["shield"] == "none" and max(r["obstacle_bumps"] for r in plain["rows"]) > 0


@pytest.mark.parametrize("argument, message", [
    ("modes=own,coin", r"modes='own,coin' is not valid \('coin' is not one\).*"
                       r"\['own', 'random', 'open'\]"),
    ("modes=random,open", "it must hold 'own'"),
    ("actions=fast", r"actions='fast' is not valid.*\['sampled', 'greedy'\]"),
    ("env.colour=red", r"env.colour is not an env setting.*'family'"),
    ("episodes=0", "episodes=0 is not valid"),
    ("benchmark_maps=2", "need benchmark="),
    ("temperature=0", "temperature=0.0 is not valid"),
    ("tau_exec=0.7", "tau_exec=0.7 needs a checkpoint whose gate is the student gate"),
    ("near=0", r"near=0 is not valid; expected an integer in \[1, 5\]"),
    ("near=6", r"near=6 is not valid; expected an integer in \[1, 5\]"),
    ("near_metric=manhattan", r"near_metric='manhattan' needs near=D"),
    ("near=1 near_metric=taxi", r"near_metric='taxi' is not valid.*'chebyshev'"),
    ("shield=cs", r"eval.shield='cs' is not valid; expected one of \['none', 'pibt', 'pibt_local', 'pibt_swap', 'pibt_local_swap'\]"),
    ("shield=pibt", r"eval.shield='pibt' is not valid with collision_system='priority'"),
])
def test_bad_input_is_refused_by_name_before_any_work(checkpoints, tmp_path, argument,
                                                     message):
    out = tmp_path / "never"
    with pytest.raises(ConfigError, match=message):
        G.main([f"checkpoint={checkpoints['always']}", *argument.split(), f"out={out}"])
    assert not out.exists()


def test_the_command_exits_2_with_one_line(checkpoints, tmp_path):
    out = tmp_path / "never"
    for argument in ("modes=coin", f"benchmark={tmp_path / 'missing.yaml'}"):
        done = subprocess.run([sys.executable, "-m", "ucmar.analysis.gate_control",
                               f"checkpoint={checkpoints['always']}", argument, f"out={out}"],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert done.stderr.startswith("error: ") and done.stderr.count("\n") == 1
    assert not out.exists()


def test_tau_exec_moves_the_student_gate_to_another_operating_point(checkpoints, tmp_path):
    """A higher execution threshold opens the gate on fewer agent-steps of the same
    episodes (g = 1[g_hat > tau], Eq. 21), and tau = 1 never (g_hat <= 1)."""
    rates = []
    for tau in (0.0, 0.5, 1.0):
        s = G.main([f"checkpoint={checkpoints['ucmar']}", f"tau_exec={tau}", "episodes=2",
                    "num_envs=2", "actions=sampled", "modes=own", f"out={tmp_path / str(tau)}"])
        rates.append(s["summary"]["sampled"]["rate"])
    assert rates[0] >= rates[1] >= rates[2] == 0.0 and rates[0] > 0.0
    with pytest.raises(ConfigError, match=r"tau_exec=1.5 is not valid"):
        G.main([f"checkpoint={checkpoints['ucmar']}", "tau_exec=1.5", f"out={tmp_path / 'x'}"])


def test_near_tests_the_proximity_rule_in_place_of_the_own_gate(checkpoints, tmp_path):
    """With ``near=D`` mode ``own`` is the rule, named so in every output; a wider
    distance opens on at least as many agent-steps of the same episodes, and the coin
    takes the rule's measured rate. Refused beside ``tau_exec`` (it replaces that gate)."""
    rates = {}
    for d in (1, 5):
        s = G.main([f"checkpoint={checkpoints['ucmar']}", f"near={d}", "episodes=4",
                    "num_envs=2", "actions=sampled", f"out={tmp_path / str(d)}"])
        summary = s["summary"]["sampled"]
        rates[d] = summary["rate"]
        assert summary["modes"]["own"]["gate"] == f"near(d={d})" == s["tested_gate"]
        assert summary["modes"]["random"]["gate"] == f"bernoulli(p={rates[d]:.3g})"
        assert f"the proximity rule near(d={d})" in (tmp_path / str(d) / G.TABLE_MD).read_text()
    assert 0.0 < rates[1] < rates[5]  # 4 agents on a 9x9 map: someone is often 2-5 cells off
    with pytest.raises(ConfigError, match="near=2 and tau_exec=0.5 do not go together"):
        G.main([f"checkpoint={checkpoints['ucmar']}", "near=2", "tau_exec=0.5",
                f"out={tmp_path / 'never'}"])
    assert not (tmp_path / "never").exists()


def write_benchmark_episodes(folder, cells, num_agents):
    """A gate_control_episodes.csv on benchmark maps m0, m1, ... (episode seed 0):
    ``cells`` maps (actions, mode) to the per-map values, each row's ISR and CSR; gate rate
    0.5 and 1 message per agent-step throughout."""
    folder.mkdir()
    with open(folder / G.EPISODES_CSV, "w", newline="") as fh:
        w = csv.DictWriter(fh, ["actions", "mode", "episode", "map_name", "num_agents", "seed",
                                "ISR", "CSR", "gate_rate", "messages_per_agent_step"])
        w.writeheader()
        for (actions, mode), values in cells.items():
            for j, v in enumerate(values):
                w.writerow({"actions": actions, "mode": mode, "episode": j,
                            "map_name": f"m{j}", "num_agents": num_agents, "seed": 0,
                            "ISR": v, "CSR": v, "gate_rate": 0.5,
                            "messages_per_agent_step": 1.0})


def test_seeds_are_summarised_with_paired_differences_per_agent_count(tmp_path):
    """Two seeds, two instances each at 32 agents: own CSR 1, 1 / 1, 0; random 0, 1 / 0, 0;
    so own - random is +1, 0 (seed 0) and +1, 0 (seed 1): mean 0.5."""
    from ucmar.analysis import gate_control_seeds as S

    def write(folder, own, random):
        write_benchmark_episodes(folder, {("sampled", "own"): own, ("sampled", "random"): random},
                                 num_agents=32)

    write(tmp_path / "s0", [1.0, 1.0], [0.0, 1.0])
    write(tmp_path / "s1", [1.0, 0.0], [0.0, 0.0])
    rows = S.summarise([S.read_seed(tmp_path / "s0"), S.read_seed(tmp_path / "s1")])
    csr = next(r for r in rows if r["metric"] == "CSR")
    assert (csr["agents"], csr["seeds"], csr["instances"]) == (32, 2, 2)
    assert csr["own"][0] == 0.75 and csr["random"][0] == 0.25 and csr["own-random"][0] == 0.5
    assert "own-open" not in csr  # no open mode was run
    assert "| sampled | 32 | CSR | 0.750" in S.markdown(rows)
    with pytest.raises(ValueError, match="holds no gate_control_episodes.csv"):
        S.read_seed(tmp_path / "missing")


def test_a_reference_checkpoint_is_paired_by_seed_and_map(tmp_path):
    """Own CSR per map (m0, m1): seed 0 1, 1; seed 1 1, 0. The references (another
    checkpoint of each seed, sampled): seed 0 1, 0; seed 1 1, 0; an A* row of CSR 1 on
    every map beside them is not the reference's own. Own - reference: seed 0 0, +1 (mean
    0.5); seed 1 0, 0 (mean 0): mean of the seeds 0.25. The greedy cells get none."""
    import json

    from ucmar.analysis import gate_control_seeds as S

    def write(folder, own):
        write_benchmark_episodes(folder, {("sampled", "own"): own, ("greedy", "own"): own},
                                 num_agents=64)

    def reference(folder, csr, greedy=False):
        folder.mkdir()
        (folder / "benchmark_summary.json").write_text(json.dumps(
            {"strategy": "ucmar", "greedy": greedy}))
        with open(folder / "benchmark_results.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, ["policy", "map_name", "num_agents", "seed", "ISR", "CSR",
                                    "gate_rate", "messages_per_agent_step"])
            w.writeheader()
            for j, v in enumerate(csr):
                for policy, value in (("astar", 1.0), ("ucmar", v)):
                    w.writerow({"policy": policy, "map_name": f"m{j}", "num_agents": 64,
                                "seed": 0, "ISR": value, "CSR": value, "gate_rate": 1.0,
                                "messages_per_agent_step": 2.0})

    write(tmp_path / "s0", [1.0, 1.0])
    write(tmp_path / "s1", [1.0, 0.0])
    reference(tmp_path / "r0", [1.0, 0.0])
    reference(tmp_path / "r1", [1.0, 0.0])
    text = S.main([str(tmp_path / "s0"), str(tmp_path / "s1"), f"reference={tmp_path / 'r0'}",
                   f"reference={tmp_path / 'r1'}", f"out={tmp_path / 'table.md'}"])
    rows = S.summarise([S.read_seed(tmp_path / "s0"), S.read_seed(tmp_path / "s1")],
                       [S.read_reference(tmp_path / "r0"), S.read_reference(tmp_path / "r1")])
    csr = next(r for r in rows if r["metric"] == "CSR" and r["actions"] == "sampled")
    assert csr["own-reference"][0] == pytest.approx(0.25)
    rate = next(r for r in rows if r["metric"] == "gate_rate" and r["actions"] == "sampled")
    assert rate["own-reference"][0] == pytest.approx(-0.5)
    assert not any("own-reference" in r for r in rows if r["actions"] == "greedy")
    assert "| own - reference |" in text and "| sampled | 64 | CSR | 0.750" in text
    with pytest.raises(ValueError, match="1 reference folders for 2 seeds"):
        S.summarise([S.read_seed(tmp_path / "s0"), S.read_seed(tmp_path / "s1")],
                    [S.read_reference(tmp_path / "r0")])
    reference(tmp_path / "short", [1.0])
    with pytest.raises(ValueError, match=r"lacks 1 of the 2 instances, e.g. \('m1', 64"):
        S.summarise([S.read_seed(tmp_path / "s0")], [S.read_reference(tmp_path / "short")])
    reference(tmp_path / "g1", [1.0, 0.0], greedy=True)
    with pytest.raises(ValueError, match="mix greedy and sampled"):
        S.summarise([S.read_seed(tmp_path / "s0"), S.read_seed(tmp_path / "s1")],
                    [S.read_reference(tmp_path / "r0"), S.read_reference(tmp_path / "g1")])
    with pytest.raises(ValueError, match="holds no benchmark_results.csv"):
        S.read_reference(tmp_path / "s0")
    with open(tmp_path / "s1" / G.EPISODES_CSV) as fh:
        other_count = fh.read().replace(",64,", ",32,")
    (tmp_path / "n32").mkdir()
    (tmp_path / "n32" / G.EPISODES_CSV).write_text(other_count)
    with pytest.raises(ValueError, match="DIR 1 of 2 holds no greedy rows at 32 agents"):
        S.summarise([S.read_seed(tmp_path / "s0"), S.read_seed(tmp_path / "n32")])


def test_seeds_of_env_episodes_are_summarised_on_sr_and_es(tmp_path):
    """Held-out env episodes (no benchmark file): SR and ES, no agent count. Two seeds of
    three episodes: own SR 1, 0.5, 1 / 0.5, 0.5, 1 against random 0.5, 0.5, 1 / 0.5, 0, 1;
    own - random is +1/6 in each seed."""
    from ucmar.analysis import gate_control_seeds as S

    def write(folder, own, random):
        folder.mkdir()
        with open(folder / G.EPISODES_CSV, "w", newline="") as fh:
            w = csv.DictWriter(fh, ["actions", "mode", "episode", "success_rate",
                                    "episode_success", "gate_rate",
                                    "messages_per_agent_step"])
            w.writeheader()
            for mode, values in (("own", own), ("random", random)):
                for j, v in enumerate(values):
                    w.writerow({"actions": "greedy", "mode": mode, "episode": j,
                                "success_rate": v, "episode_success": float(v == 1.0),
                                "gate_rate": 0.4, "messages_per_agent_step": 1.0})

    write(tmp_path / "s0", [1.0, 0.5, 1.0], [0.5, 0.5, 1.0])
    write(tmp_path / "s1", [0.5, 0.5, 1.0], [0.5, 0.0, 1.0])
    rows = S.summarise([S.read_seed(tmp_path / "s0"), S.read_seed(tmp_path / "s1")])
    sr = next(r for r in rows if r["metric"] == "success_rate")
    assert (sr["agents"], sr["seeds"], sr["instances"]) == ("-", 2, 3)
    assert sr["own-random"][0] == pytest.approx(1 / 6)
    es = next(r for r in rows if r["metric"] == "episode_success")
    assert es["own"][0] == pytest.approx(0.5) and es["random"][0] == pytest.approx(1 / 3)
    assert not any(r["metric"] == "CSR" for r in rows)
    # own and random ended alike in episodes 1 and 2 of seed 0 (SR 0.5, 1) and 0, 2 of seed 1
    assert sr["identical"] == {"own-random": 4}
    assert "| greedy | - | 4 of 6 |" in S.markdown(rows)


def test_same_outcome_ignores_only_the_gate_columns():
    row = {"episode": 0, "success_rate": 1.0, "sum_of_costs": 12.0, "gate_rate": 0.5,
           "messages_per_agent_step": 1.5}
    assert G.same_outcome(row, {**row, "gate_rate": 1.0, "messages_per_agent_step": 3.0})
    assert not G.same_outcome(row, {**row, "sum_of_costs": 13.0})
    assert not G.same_outcome(row, {**row, "success_rate": 0.5})
