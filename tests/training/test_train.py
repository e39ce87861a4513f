"""Tiny end-to-end training runs, resume equivalence, checkpoints, loss weights."""

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from helpers import ppo_loss
from tensordict import TensorDict

from ucmar import keys
from ucmar.compute import resolve_precision
from ucmar.config import ConfigError, comm_preset
from ucmar.losses.objective import UcmarLoss
from ucmar.pipeline import run_experiment
from ucmar.strategies import STRATEGIES, build_policy
from ucmar.training import loop
from ucmar.training.advantages import compute_advantages, penalise_communication
from ucmar.training.checkpoint import CheckpointError, resume_state

TIMING = {"fps", "collect_s", "iteration_s"}
STRATEGY_CONFIGS = {name: comm_preset(name) for name in STRATEGIES}  # conf/comm/*.yaml


def read_rows(run_dir):
    with open(Path(run_dir) / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


@pytest.mark.parametrize("name", sorted(STRATEGY_CONFIGS))
def test_every_strategy_trains_with_finite_losses(tiny, name):
    cfg = tiny(comm=STRATEGY_CONFIGS[name])
    _, last_row = loop.train(cfg)
    rows = read_rows(cfg.run_dir)
    assert len(rows) == 4 and last_row["frames"] == 128
    for row in rows:
        for k, v in row.items():
            if k.startswith("loss_"):
                assert torch.isfinite(torch.tensor(float(v))), (k, v)
    # a teacher's gate loss exactly where there is a student gate
    assert ("loss_gate" in rows[0]) == (STRATEGY_CONFIGS[name].gate == "student")
    run = Path(cfg.run_dir)
    assert (run / "checkpoint.pt").is_file() and (run / "config.yaml").is_file()


def test_run_experiment_writes_results_figures_and_an_exported_actor(tiny):
    cfg = tiny(eval=replace(tiny().eval, references=True))
    summary = run_experiment(cfg)
    run = Path(cfg.run_dir)
    for name in ("results.json", "eval_episodes.csv", "policy.pt", "figures/training_curves.png",
                 "figures/map.png"):
        assert (run / name).is_file(), name
    saved = json.loads((run / "results.json").read_text())
    assert set(saved["references"]) == {"uniform_random", "astar"}
    mean, low, high = saved["eval"]["success_rate"]
    assert 0.0 <= low <= mean <= high <= 1.0
    assert summary["eval"]["gate_rate"][0] == saved["eval"]["gate_rate"][0]
    # the exported actor runs on a plain env tensordict, with a hard gate
    from ucmar.envs import make_env

    actor = torch.load(run / "policy.pt", weights_only=False)
    td = actor(make_env("random", 3, size=8).reset())
    assert td.get(keys.ACTION).shape == (3,)
    assert set(td.get(keys.GATE).unique().tolist()) <= {0.0, 1.0}


class Killed(Exception):
    pass


@pytest.mark.parametrize("value_norm", [False, True])
def test_resumed_run_repeats_the_uninterrupted_one(tiny, tmp_path, monkeypatch, value_norm):
    # with value normalisation the return statistics travel in the checkpoint too
    def config(name):
        cfg = tiny(run_dir=str(tmp_path / name))
        return replace(cfg, model=replace(cfg.model, value_norm=value_norm))

    full = config("full")
    loop.train(full)
    saved = torch.load(Path(full.run_dir) / "checkpoint.pt", weights_only=False)["policy"]
    assert ("critic.return_norm.debias" in saved) == value_norm
    if value_norm:  # 4 rollouts folded in: 1 - 0.99 ** 4
        assert saved["critic.return_norm.debias"].item() == pytest.approx(1 - 0.99 ** 4)

    broken = config("broken")
    real_stats = loop.rollout_stats
    calls = {"n": 0}

    def dying_stats(batch):  # dies in iteration 3, after the checkpoint of iteration 2
        calls["n"] += 1
        if calls["n"] == 3:
            raise Killed
        return real_stats(batch)

    monkeypatch.setattr(loop, "rollout_stats", dying_stats)
    with pytest.raises(Killed):
        loop.train(broken)
    monkeypatch.setattr(loop, "rollout_stats", real_stats)
    assert len(read_rows(broken.run_dir)) == 2
    loop.train(replace(broken, resume=True))
    assert read_rows(broken.run_dir) == read_rows(full.run_dir)
    # resuming a finished run does nothing
    _, last = loop.train(replace(broken, resume=True))
    assert last["frames"] == 128 and read_rows(broken.run_dir) == read_rows(full.run_dir)


def test_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tiny, monkeypatch):
    cfg = tiny()
    real = UcmarLoss.forward
    calls = {"n": 0}

    def poisoned(self, td):
        out = real(self, td)
        calls["n"] += 1
        if calls["n"] > 4:  # iteration 3 (2 minibatches per iteration)
            out.set("loss_objective", torch.tensor(float("nan")))
        return out

    monkeypatch.setattr(UcmarLoss, "forward", poisoned)
    with pytest.raises(loop.NonFiniteLossError, match="non-finite loss"):
        loop.train(cfg)
    saved = torch.load(Path(cfg.run_dir) / "checkpoint.pt", weights_only=False)
    assert saved["iteration"] == 2


def test_corrupt_checkpoint_gets_a_clear_error_and_is_left_alone(tiny):
    cfg = tiny(resume=True)
    path = Path(cfg.run_dir) / "checkpoint.pt"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="checkpoint.pt.*not a readable"):
        loop.train(cfg)
    assert path.read_bytes() == b"not a checkpoint"


def test_checkpoint_of_another_config_is_refused(tiny):
    cfg = tiny()
    loop.train(cfg)
    other = replace(cfg, resume=True, comm=STRATEGY_CONFIGS["none"])
    with pytest.raises(CheckpointError, match="comm.name: checkpoint 'ucmar' != the resumed run 'none'"):
        loop.train(other)


def test_a_run_records_its_precision_and_may_resume_with_another(tiny):
    cfg = tiny()
    loop.train(cfg)
    saved = torch.load(Path(cfg.run_dir) / "checkpoint.pt", weights_only=False)
    assert saved["precision"] == resolve_precision(cfg.algo.precision).value
    other = "bf16" if saved["precision"] == "fp32" else "fp32"
    # the precision is the machine's choice, not the experiment's: a resume may set it
    resumed = replace(cfg, resume=True, algo=replace(cfg.algo, precision=other))
    assert resume_state(resumed)["precision"] == saved["precision"]
    with pytest.raises(CheckpointError, match="algo.lr: checkpoint"):  # the experiment's keys
        resume_state(replace(resumed, algo=replace(resumed.algo, lr=cfg.algo.lr * 2)))


def test_a_finished_run_is_not_overwritten(tiny):
    cfg = tiny()
    loop.train(cfg)
    before = (Path(cfg.run_dir) / "metrics.csv").read_text()
    with pytest.raises(ConfigError, match="already holds a run; resume=true continues it"):
        loop.train(cfg)
    assert (Path(cfg.run_dir) / "metrics.csv").read_text() == before


def test_communication_penalty_subtracts_lambda_per_open_gate():
    gate = torch.tensor([[[[1.0], [0.0], [1.0]]]])  # (B=1, T=1, N=3, 1)
    batch = TensorDict({
        "agents": {"gate": gate, "active": torch.tensor([[[True, True, False]]])},
        "next": {"agents": {"reward": torch.full((1, 1, 3, 1), 0.5)}},
    }, batch_size=[1, 1])
    penalise_communication(batch, 0.1, team=False)
    # agent 0 opened its gate: 0.5 - 0.1; agent 1 did not; agent 2 is inactive: no charge
    assert batch.get(("next", *keys.REWARD)).flatten().tolist() == pytest.approx([0.4, 0.5, 0.5])
    batch.set(("next", *keys.REWARD), torch.full((1, 1, 3, 1), 0.5))
    penalise_communication(batch, 0.3, team=True)  # each pays 0.3 * mean gate = 0.3 / 3
    assert batch.get(("next", *keys.REWARD)).flatten().tolist() == pytest.approx([0.4] * 3)


def test_gae_stops_at_each_agents_own_termination():
    class ConstantValue(torch.nn.Module):
        def forward(self, td):
            td.set(keys.STATE_VALUE, torch.ones(*td.get(keys.ACTIVE).shape, 1))
            return td

    t = torch.tensor
    batch = TensorDict({
        "agents": {"active": torch.ones(1, 2, 2, dtype=torch.bool)},
        "next": {"done": torch.zeros(1, 2, 1, dtype=torch.bool), "agents": {
            "active": torch.ones(1, 2, 2, dtype=torch.bool),
            "reward": t([[[[1.0], [0.0]], [[0.0], [0.0]]]]),
            "done": t([[[[True], [False]], [[True], [False]]]]),
            "terminated": t([[[[True], [False]], [[True], [False]]]]),
        }},
    }, batch_size=[1, 2])
    compute_advantages(batch, ConstantValue(), gamma=0.5, lmbda=1.0)
    adv = batch.get(keys.ADVANTAGE)[0, :, :, 0]
    # agent 0 ends at t=0: A_0 = 1 - V = 0.  agent 1 never ends, V = 1 everywhere:
    # delta = 0 + 0.5 * 1 - 1 = -0.5;  A_1 = -0.5 (bootstrapped), A_0 = -0.5 + 0.5 * -0.5
    assert adv[:, 0].tolist()[0] == pytest.approx(0.0)
    assert adv[:, 1].tolist() == pytest.approx([-0.75, -0.5])


def _gate_grad(cfg, beta_g):
    torch.manual_seed(0)
    from ucmar.envs.factory import make_env_from_config

    env = make_env_from_config(cfg.env, num_envs=2, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side)
    roll = env.rollout(4, policy.actor, break_when_any_done=False)
    compute_advantages(roll, policy.value, 0.99, 0.95)
    loss = ppo_loss(policy, cfg.comm, beta_g=beta_g, beta_v=0.0, beta_e=0.0)(roll.reshape(-1))
    policy.zero_grad()
    loss.get("loss_gate").backward()
    return [p.grad for p in policy.parts.gate.parameters()]


def test_beta_g_zero_leaves_the_gate_network_untouched_by_the_gate_loss(tiny):
    cfg = tiny()
    grads = _gate_grad(cfg, beta_g=0.0)
    assert all(g is None or torch.count_nonzero(g) == 0 for g in grads)
    grads = _gate_grad(cfg, beta_g=1.0)
    assert any(g is not None and torch.count_nonzero(g) > 0 for g in grads)


def test_recurrent_core_trains_end_to_end(tiny):  # its resets: tests/modules/test_actor.py
    cfg = tiny(comm=STRATEGY_CONFIGS["ic3net"], model=replace(tiny().model, recurrent="gru"))
    summary = run_experiment(cfg)
    rows = read_rows(cfg.run_dir)
    # 4 iterations of num_envs * rollout_steps = 2 * 16 = 32 frames
    assert [int(r["frames"]) for r in rows] == [32, 64, 96, 128]
    assert all(torch.isfinite(torch.tensor(float(r["loss_objective"]))) for r in rows)
    # the GRU was trained and saved: its weights are in the checkpoint and moved from init
    state = torch.load(Path(cfg.run_dir) / "checkpoint.pt", weights_only=False)["policy"]
    torch.manual_seed(cfg.seed)
    fresh = build_policy(cfg.comm, cfg.model, 2 * cfg.env.obs_radius + 1)
    core_ids = {id(p) for p in fresh.parts.core.parameters()}
    gru = [name for name, p in fresh.named_parameters() if id(p) in core_ids]
    assert len(gru) == 4  # GRUCell: weight_ih, weight_hh, bias_ih, bias_hh
    init = fresh.state_dict()
    assert all(not torch.equal(state[name], init[name]) for name in gru)
    # eval: eval.episodes episodes of 3 agents, so each episode's SR is a multiple of 1/3,
    # and the summary is their mean
    with open(Path(cfg.run_dir) / "eval_episodes.csv", newline="") as fh:
        episodes = [float(r["success_rate"]) for r in csv.DictReader(fh)
                    if r["policy"] == "ic3net"]
    assert len(episodes) == cfg.eval.episodes == 4
    assert all(abs(3 * sr - round(3 * sr)) < 1e-6 for sr in episodes)
    assert summary["eval"]["success_rate"][0] == pytest.approx(sum(episodes) / 4)


def test_gae_reuses_the_next_steps_value_only_inside_an_episode(tiny):
    """V(next) from one pass over the batch must equal a separate pass over ("next")."""
    from ucmar.envs.factory import make_env_from_config

    cfg = tiny()
    torch.manual_seed(0)
    env = make_env_from_config(cfg.env, num_envs=2, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side)
    roll = env.rollout(40, policy.actor, break_when_any_done=False)  # max_steps 16: resets
    assert roll.get(("next", "done")).any()
    compute_advantages(roll, policy.value, 0.9, 0.8)
    fast = roll.get(keys.ADVANTAGE).clone()
    from torchrl.objectives.value.functional import vec_generalized_advantage_estimate

    with torch.no_grad():
        value = policy.value(roll.clone()).get(keys.STATE_VALUE)
        next_value = policy.value(roll.get("next").clone()).get(keys.STATE_VALUE)
    slow, _ = vec_generalized_advantage_estimate(
        0.9, 0.8, value, next_value, roll.get(("next", *keys.REWARD)),
        roll.get(("next", *keys.DONE)), roll.get(("next", *keys.TERMINATED)), time_dim=1)
    torch.testing.assert_close(fast, slow)
