"""ucmar.evaluate on a real tiny checkpoint: zero-shot, OOD, refusals, and the chain into
the analyses."""

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace

import pytest

from ucmar.analysis import generalization, strategies
from ucmar.checkpoint_evaluation import (
    IncompatibleCheckpointError,
    default_out_dir,
    evaluate_checkpoint,
    interface_mismatches,
)
from ucmar.config import ConfigError, EnvConfig
from ucmar.training.checkpoint import CheckpointError, load_checkpoint


def test_zero_shot_at_another_agent_count_writes_episodes_and_summary(tiny_run, tmp_path):
    out = tmp_path / "eval"
    s = evaluate_checkpoint(tiny_run / "checkpoint.pt", None, 4, num_agents=5, num_envs=2,
                            references=True, out=out)
    assert s["strategy"] == "ucmar" and s["zero_shot"] and not s["out_of_distribution"]
    assert s["trained_env"]["num_agents"] == 3 and s["eval_env"]["num_agents"] == 5
    assert s["env_differences"] == {"num_agents": [3, 5]}
    assert s["iteration"] == load_checkpoint(tiny_run / "checkpoint.pt")["iteration"]
    for metric in ("success_rate", "episode_success", "sum_of_costs", "gate_rate"):
        mean, low, high = s["eval"][metric]
        assert low <= mean <= high
        assert len(s["per_episode"]["ucmar"][metric]) == 4
    assert set(s["references"]) == {"uniform_random", "astar"}
    with open(out / "eval_episodes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["policy"] for r in rows].count("ucmar") == 4 and len(rows) == 12
    saved = json.loads((out / "eval_summary.json").read_text())
    assert saved["eval_env"]["num_agents"] == 5 and "per_episode" not in saved
    # SOC sums over the 5 agents: at most 5 * max_steps
    assert max(s["per_episode"]["ucmar"]["sum_of_costs"]) <= 5 * 16


def test_same_seed_same_episodes_and_default_folder(tiny_run, tmp_path):
    env = EnvConfig(family="mazes", num_agents=3, size=9, max_steps=16)
    a = evaluate_checkpoint(tiny_run / "checkpoint.pt", env, 2, num_envs=2, seed=3)
    b = evaluate_checkpoint(tiny_run / "checkpoint.pt", env, 2, num_envs=2, seed=3)
    assert a["per_episode"] == b["per_episode"] and a["out_of_distribution"]
    assert a["env_differences"]["family"] == ["random", "mazes"]
    assert default_out_dir(tiny_run / "checkpoint.pt", env) == tiny_run / "eval" / "mazes_n3"


def test_refuses_an_obs_radius_mismatch_before_any_work(tiny_run, tmp_path):
    env = EnvConfig(family="random", num_agents=3, size=8, max_steps=16, obs_radius=3,
                    map_options={"density": 0.2})
    out = tmp_path / "never"
    with pytest.raises(IncompatibleCheckpointError) as info:
        evaluate_checkpoint(tiny_run / "checkpoint.pt", env, 4, out=out)
    msg = str(info.value)
    assert "env.obs_radius: checkpoint 5 != requested 3" in msg
    assert "(3, 11, 11)" in msg and "(3, 7, 7)" in msg
    assert isinstance(info.value, CheckpointError)
    assert not out.exists()
    assert interface_mismatches({"obs_radius": 5, "size": 8}, {"obs_radius": 5, "size": 30}) == []
    guided = {"obs_radius": 2, "observation": "guided"}  # 3 + 4 channels, side 2 * 2 + 1
    assert interface_mismatches(guided, {"obs_radius": 2, "observation": "pogema"}) == [
        "env.observation: checkpoint 'guided' != requested 'pogema' (the network reads "
        "observations (7, 5, 5), the env would give (3, 5, 5))"]


def test_missing_corrupt_checkpoint_and_bad_env(tiny_run, tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        evaluate_checkpoint(tmp_path / "nope.pt", None, 2)
    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable ucmar checkpoint"):
        evaluate_checkpoint(bad, None, 2)
    with pytest.raises(ConfigError, match="cannot be built"):  # 200 agents on an 8x8 map
        evaluate_checkpoint(tiny_run / "checkpoint.pt", None, 2, num_agents=200)
    env = replace(EnvConfig(), family="nowhere")
    with pytest.raises(ConfigError, match="env.family"):
        evaluate_checkpoint(tiny_run / "checkpoint.pt", env, 2)


def test_cli_refuses_the_mismatch_with_exit_code_2(tiny_run, tmp_path):
    ckpt = tiny_run / "checkpoint.pt"  # its folder name holds '=' and ',': quote for Hydra
    proc = subprocess.run(
        [sys.executable, "-m", "ucmar.evaluate", f"checkpoint='{ckpt}'", "env=random",
         "env.obs_radius=3", "episodes=2"], capture_output=True, text=True, cwd=tmp_path,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"}, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "obs_radius: checkpoint 5 != requested 3" in proc.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written, no outputs/ folder


def test_chain_run_dir_to_analyses(tiny_run, tmp_path):
    """A real run directory through strategies and generalization (evaluating on the fly
    and then reading the cached evaluation)."""
    res = strategies.main([f"runs={tiny_run.parent}", f"out={tmp_path / 's'}",
                           "methods=ucmar"])
    assert {r["method"] for r in res["rows"]} == {"ucmar"} and res["png"] is not None
    args = [f"runs={tiny_run.parent}", f"out={tmp_path / 'g'}", "episodes=2", "num_envs=2",
            "methods=ucmar", "targets=mazes", "train_agents=3", "agents=3,6"]
    first = generalization.main(args)
    assert {r["num_agents"] for r in first["scaling_rows"]} == {3, 6}
    assert {r["eval_family"] for r in first["ood_rows"]} == {"mazes"}
    md = (tmp_path / "g" / "generalization.md").read_text()
    assert "computed: 1" in md and "computed: 2" in md
    second = generalization.main(args + ["evaluate=false"])
    assert second["scaling_rows"] == first["scaling_rows"]  # read back from <run>/eval/
    assert sorted(p.name for p in (tiny_run / "eval").iterdir()) == [
        "mazes_n3", "random_n3", "random_n6"]


def test_a_near_zero_temperature_samples_the_greedy_actions(tiny_run):
    # softmax(logits / 1e-6) puts all its mass on the argmax: the greedy episodes again
    ckpt = tiny_run / "checkpoint.pt"
    greedy = evaluate_checkpoint(ckpt, None, 4, num_envs=2, seed=1, greedy=True)
    cold = evaluate_checkpoint(ckpt, None, 4, num_envs=2, seed=1, temperature=1e-6)
    warm = evaluate_checkpoint(ckpt, None, 4, num_envs=2, seed=1)
    assert cold["temperature"] == 1e-6 and warm["temperature"] == 1.0
    for metric in ("sum_of_costs", "collisions", "success_rate"):
        assert cold["per_episode"]["ucmar"][metric] == greedy["per_episode"]["ucmar"][metric]
    assert warm["per_episode"]["ucmar"] != greedy["per_episode"]["ucmar"]


def test_the_shield_is_recorded_refused_by_name_and_leaves_no_collision(tiny_run, tmp_path):
    ckpt = tiny_run / "checkpoint.pt"
    soft = {**load_checkpoint(ckpt)["config"]["env"], "collision_system": "soft"}
    shielded = evaluate_checkpoint(ckpt, soft, 4, num_envs=2, seed=1, shield="pibt",
                                   out=tmp_path / "shielded")
    assert shielded["shield"] == "pibt"
    assert json.loads((tmp_path / "shielded" / "eval_summary.json").read_text())["shield"] == "pibt"
    assert set(shielded["per_episode"]["ucmar"]["collisions"]) == {0.0}
    out = tmp_path / "refused"
    with pytest.raises(ConfigError, match=r"eval.shield='cs' is not valid.*\['none', 'pibt', 'pibt_local', 'pibt_swap', 'pibt_local_swap'\]"):
        evaluate_checkpoint(ckpt, soft, 4, num_envs=2, shield="cs", out=out)
    with pytest.raises(ConfigError, match=r"collision_system='priority'; expected 'none'"):
        evaluate_checkpoint(ckpt, None, 4, num_envs=2, shield="pibt", out=out)  # its own env
    with pytest.raises(ConfigError, match=r"eval.shield='pibt_local' is not valid with collision"):
        evaluate_checkpoint(ckpt, None, 4, num_envs=2, shield="pibt_local", out=out)
    with pytest.raises(ConfigError, match=r"'pibt_swap' reads the guidance channels.*'pogema'"):
        evaluate_checkpoint(ckpt, soft, 4, num_envs=2, shield="pibt_swap", out=out)
    assert not out.exists()
